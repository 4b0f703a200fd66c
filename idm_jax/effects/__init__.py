"""The effects the paper's model leaves out (docs/data-formats.md), one module each.

Every effect is an :class:`idm_jax.AbstractEffect` with a ClassVar `name` equal to its
vocabulary name, parameters as array leaves whose null value (the constructor's
default) reduces it to the paper's model, and `param_info` (field -> (transform,
typical scale)) for the fitter. Compose them: ``IDM(params, [ExternalForce(0.05),
SensorGain(g=0.01)])``.

`probe` (field -> value) is the step used for the score test's finite difference
from the null value; `report()` gives the parameters (and derived ones such as a
corner frequency) as they appear in the diagnosis report.
"""

from .amplifier_bandwidth import AmplifierBandwidth as AmplifierBandwidth
from .external_force import ExternalForce as ExternalForce
from .friction_position_dependence import (
    FrictionPositionDependence as FrictionPositionDependence,
)
from .mount_compliance import MountCompliance as MountCompliance
from .normal_force_modulation import NormalForceModulation as NormalForceModulation
from .piezo_creep import PiezoCreep as PiezoCreep
from .preload_spring import PreloadSpring as PreloadSpring
from .rate_dependent_hysteresis import RateDependentHysteresis as RateDependentHysteresis
from .sensor_gain import SensorGain as SensorGain
from .sensor_lowpass import SensorLowpass as SensorLowpass

#: vocabulary name -> effect class, in the order of docs/data-formats.md
EFFECTS = {
    cls.name: cls
    for cls in (
        AmplifierBandwidth,
        PiezoCreep,
        ExternalForce,
        PreloadSpring,
        FrictionPositionDependence,
        NormalForceModulation,
        MountCompliance,
        RateDependentHysteresis,
        SensorLowpass,
        SensorGain,
    )
}
VOCABULARY = tuple(EFFECTS)


def get_effect(name: str):
    """The effect class of a vocabulary name (a clear error for an unknown one)."""
    try:
        return EFFECTS[name]
    except KeyError:
        raise ValueError(
            f"unknown effect {name!r}; the vocabulary is {', '.join(VOCABULARY)}"
        ) from None


def null_effect(name: str):
    """The effect at its null value (the paper's model)."""
    return get_effect(name)()
