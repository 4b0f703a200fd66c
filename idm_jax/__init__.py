"""idm_jax: a differentiable JAX model of the piezoelectric impact drive mechanism.

``import idm_jax`` turns on JAX's float64 (``jax_enable_x64``), which the model needs;
set ``IDM_JAX_NO_X64=1`` before importing to keep your program's setting (idm_jax then
raises a clear error instead of computing in float32).
"""

from importlib.metadata import PackageNotFoundError, version

from . import _config
from . import waveforms as waveforms
from ._config import X64Error as X64Error, enable_x64 as enable_x64
from ._friction import (
    leuven_bristle_rate as leuven_bristle_rate,
    leuven_force as leuven_force,
    stribeck as stribeck,
)
from ._hysteresis import bouc_wen_rate as bouc_wen_rate
from ._model import AbstractEffect as AbstractEffect, FixedBody as FixedBody, IDM as IDM
from ._params import (
    PARAMETER_TABLE as PARAMETER_TABLE,
    IDMParams as IDMParams,
    ParameterError as ParameterError,
)
from ._simulate import (
    DEFAULT_SOLVER as DEFAULT_SOLVER,
    FAST_SOLVER as FAST_SOLVER,
    FixedBodyTrajectory as FixedBodyTrajectory,
    SimulationError as SimulationError,
    SolverConfig as SolverConfig,
    Trajectory as Trajectory,
    simulate as simulate,
    simulate_fixed_body as simulate_fixed_body,
    simulate_final as simulate_final,
)
from ._unrolled import UnrolledDopri5 as UnrolledDopri5
from ._unrolled import UnrolledDopri8 as UnrolledDopri8
from ._unrolled import UnrolledTsit5 as UnrolledTsit5
from ._vector_field import (
    STATE_NAMES as STATE_NAMES,
    fixed_body_vector_field as fixed_body_vector_field,
    idm_rates as idm_rates,
    idm_vector_field as idm_vector_field,
)
from .waveforms import WaveformError as WaveformError
from . import fit as fit  # the module: idm_jax.fit.fit, idm_jax.fit.fit_batch, ...
from .fit import (
    FitError as FitError,
    FitResult as FitResult,
    fit_batch as fit_batch,
    residual_function as residual_function,
)
from ._errors import IDMError as IDMError
from .adaptive import (
    AdaptiveError as AdaptiveError,
    AdaptiveResult as AdaptiveResult,
    adaptive_identify as adaptive_identify,
    projection_law as projection_law,
    recover_h as recover_h,
)
from . import sweep as sweep
from ._sharding import (
    batch_mesh as batch_mesh,
    initialize_distributed as initialize_distributed,
    sharded_vmap as sharded_vmap,
    simulate_batch as simulate_batch,
    stack as stack,
)
from ._freeform import Fourier as Fourier, fourier_fit as fourier_fit
from . import design as design
from .design import (
    Constraints as Constraints,
    DesignError as DesignError,
    FreeformFamily as FreeformFamily,
    SuperellipseFamily as SuperellipseFamily,
    make_family as make_family,
    mean_velocity as mean_velocity,
    optimize as optimize,
    step_per_cycle as step_per_cycle,
)
from . import compensator as compensator
from .compensator import (
    Compensated as Compensated,
    CompensatorClipWarning as CompensatorClipWarning,
    compensate as compensate,
)
from . import reproduce as reproduce  # the paper's Section 6: `idm reproduce`
from .reproduce import (
    run_reproduction as run_reproduction,
    write_reproduction as write_reproduction,
)

from . import effects as effects  # the missing-physics library (docs/data-formats.md's vocabulary)
from . import diagnose as diagnose  # idm_jax.diagnose.diagnose(case): name missing physics
from . import synth_cases as synth_cases  # cases with effects concealed in them
from .diagnose import Diagnosis as Diagnosis
from .effects import (
    AmplifierBandwidth as AmplifierBandwidth,
    ExternalForce as ExternalForce,
    FrictionPositionDependence as FrictionPositionDependence,
    MountCompliance as MountCompliance,
    NormalForceModulation as NormalForceModulation,
    PiezoCreep as PiezoCreep,
    PreloadSpring as PreloadSpring,
    RateDependentHysteresis as RateDependentHysteresis,
    SensorGain as SensorGain,
    SensorLowpass as SensorLowpass,
)

from . import neural as neural

try:
    __version__ = version("idm_jax")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0"

del _config, PackageNotFoundError, version
