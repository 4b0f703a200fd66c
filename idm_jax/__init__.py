"""idm_jax: a differentiable JAX model of the piezoelectric impact drive mechanism.

``import idm_jax`` turns on JAX's float64 (``jax_enable_x64``), which the model needs;
set ``IDM_JAX_NO_X64=1`` before importing to keep your session's setting (idm_jax then
raises a clear error instead of computing in float32).

The package loads lazily: ``import idm_jax`` itself imports neither JAX nor the model
(so that ``idm --help`` answers at once); each name below is imported on first use.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from typing import TYPE_CHECKING, Any

from ._errors import IDMError as IDMError

# Float64 without importing JAX: JAX reads JAX_ENABLE_X64 when it is first imported;
# a JAX imported already is switched now (what ``import idm_jax`` always did).
if os.environ.get("IDM_JAX_NO_X64", "0") not in ("1", "true", "yes"):
    if "jax" in sys.modules:
        importlib.import_module("._config", __name__)  # enables x64
    else:
        os.environ["JAX_ENABLE_X64"] = "1"

# name -> the submodule that defines it (the public API; static tools read the
# TYPE_CHECKING block below, which must list the same names: tests check it)
_EXPORTS: dict[str, tuple[str, ...]] = {
    "_config": ("X64Error", "enable_x64"),
    "_friction": ("leuven_bristle_rate", "leuven_force", "stribeck"),
    "_hysteresis": ("bouc_wen_rate",),
    "_model": ("AbstractEffect", "FixedBody", "IDM", "QuasiStatic"),
    "_rig": ("drive_bandwidth", "pe_resonance", "rig_form"),
    "_simulate_qs": ("simulate_quasi_static",),
    "_params": (
        "CHOSEN_BOUC_WEN",
        "LITERAL_BOUC_WEN",
        "PARAMETER_TABLE",
        "IDMParams",
        "ParameterError",
    ),
    "_simulate": (
        "DEFAULT_SOLVER",
        "FAST_SOLVER",
        "FixedBodyTrajectory",
        "SimulationError",
        "SolverConfig",
        "TSIT5_SOLVER",
        "Trajectory",
        "simulate",
        "simulate_fixed_body",
        "simulate_final",
    ),
    "_unrolled": ("UnrolledDopri5", "UnrolledDopri8", "UnrolledTsit5"),
    "_vector_field": ("STATE_NAMES", "fixed_body_vector_field", "idm_rates", "idm_vector_field"),
    "waveforms": ("WaveformError",),
    "fit": ("FitError", "FitResult", "fit_batch", "residual_function"),
    "identification": ("Identification", "identify"),
    "adaptive": (
        "AdaptiveError",
        "AdaptiveResult",
        "adaptive_identify",
        "filtered_identify",
        "projection_law",
        "recover_h",
    ),
    "_sharding": (
        "batch_mesh",
        "initialize_distributed",
        "sharded_vmap",
        "simulate_batch",
        "stack",
    ),
    "_freeform": ("Fourier", "fourier_fit"),
    "design": (
        "Constraints",
        "DesignError",
        "FreeformFamily",
        "SuperellipseFamily",
        "make_family",
        "mean_velocity",
        "optimize",
        "step_per_cycle",
    ),
    "compensator": ("Compensated", "CompensatorClipWarning", "compensate"),
    "reproduce": ("run_reproduction", "write_reproduction"),
    "diagnose": ("Diagnosis",),
    "effects": (
        "AmplifierBandwidth",
        "ExternalForce",
        "FrictionPositionDependence",
        "MountCompliance",
        "NormalForceModulation",
        "PiezoCreep",
        "PreloadSpring",
        "RateDependentHysteresis",
        "SensorGain",
        "SensorLowpass",
    ),
}
#: public submodules, reachable as attributes (``idm_jax.waveforms``, ``idm_jax.fit``: the
#: fitting layer, whose function is ``idm_jax.fit.fit``, ...)
_SUBMODULES = (
    "waveforms",
    "io",
    "fit",
    "identification",
    "adaptive",
    "sweep",
    "design",
    "compensator",
    "reproduce",
    "effects",
    "diagnose",
    "synth",
    "synth_cases",
    "neural",
    "slider",
)
_WHERE = {name: mod for mod, names in _EXPORTS.items() for name in names}

__all__ = sorted({"IDMError", "__version__", *_WHERE, *_SUBMODULES})


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("idm_jax")
    except PackageNotFoundError:  # running from a source tree
        return "0.0.0"


def __getattr__(name: str) -> Any:
    if name == "__version__":
        value: Any = _version()
    elif name in _WHERE:
        importlib.import_module("._config", __name__)  # x64 before anything is built
        value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    elif not name.startswith("__") and importlib.util.find_spec(f"{__name__}.{name}"):
        importlib.import_module("._config", __name__)
        value = importlib.import_module(f".{name}", __name__)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:  # what static tools (mypy, mkdocstrings) see
    from . import (
        adaptive as adaptive,
        compensator as compensator,
        design as design,
        diagnose as diagnose,
        effects as effects,
        fit as fit,
        identification as identification,
        io as io,
        neural as neural,
        reproduce as reproduce,
        slider as slider,
        sweep as sweep,
        synth as synth,
        synth_cases as synth_cases,
        waveforms as waveforms,
    )
    from ._config import X64Error as X64Error, enable_x64 as enable_x64
    from ._freeform import Fourier as Fourier, fourier_fit as fourier_fit
    from ._friction import (
        leuven_bristle_rate as leuven_bristle_rate,
        leuven_force as leuven_force,
        stribeck as stribeck,
    )
    from ._hysteresis import bouc_wen_rate as bouc_wen_rate
    from ._model import (
        IDM as IDM,
        AbstractEffect as AbstractEffect,
        FixedBody as FixedBody,
        QuasiStatic as QuasiStatic,
    )
    from ._params import (
        CHOSEN_BOUC_WEN as CHOSEN_BOUC_WEN,
        LITERAL_BOUC_WEN as LITERAL_BOUC_WEN,
        PARAMETER_TABLE as PARAMETER_TABLE,
        IDMParams as IDMParams,
        ParameterError as ParameterError,
    )
    from ._rig import (
        drive_bandwidth as drive_bandwidth,
        pe_resonance as pe_resonance,
        rig_form as rig_form,
    )
    from ._sharding import (
        batch_mesh as batch_mesh,
        initialize_distributed as initialize_distributed,
        sharded_vmap as sharded_vmap,
        simulate_batch as simulate_batch,
        stack as stack,
    )
    from ._simulate import (
        DEFAULT_SOLVER as DEFAULT_SOLVER,
        FAST_SOLVER as FAST_SOLVER,
        TSIT5_SOLVER as TSIT5_SOLVER,
        FixedBodyTrajectory as FixedBodyTrajectory,
        SimulationError as SimulationError,
        SolverConfig as SolverConfig,
        Trajectory as Trajectory,
        simulate as simulate,
        simulate_final as simulate_final,
        simulate_fixed_body as simulate_fixed_body,
    )
    from ._simulate_qs import simulate_quasi_static as simulate_quasi_static
    from ._unrolled import (
        UnrolledDopri5 as UnrolledDopri5,
        UnrolledDopri8 as UnrolledDopri8,
        UnrolledTsit5 as UnrolledTsit5,
    )
    from ._vector_field import (
        STATE_NAMES as STATE_NAMES,
        fixed_body_vector_field as fixed_body_vector_field,
        idm_rates as idm_rates,
        idm_vector_field as idm_vector_field,
    )
    from .adaptive import (
        AdaptiveError as AdaptiveError,
        AdaptiveResult as AdaptiveResult,
        adaptive_identify as adaptive_identify,
        filtered_identify as filtered_identify,
        projection_law as projection_law,
        recover_h as recover_h,
    )
    from .compensator import (
        Compensated as Compensated,
        CompensatorClipWarning as CompensatorClipWarning,
        compensate as compensate,
    )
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
    from .fit import (
        FitError as FitError,
        FitResult as FitResult,
        fit_batch as fit_batch,
        residual_function as residual_function,
    )
    from .identification import Identification as Identification, identify as identify
    from .reproduce import (
        run_reproduction as run_reproduction,
        write_reproduction as write_reproduction,
    )
    from .waveforms import WaveformError as WaveformError

    __version__: str
