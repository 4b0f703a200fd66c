r"""`sensor_gain`: a gain error or a quadratic nonlinearity of the displacement sensor.

$$x_{meas} = (1 + g)\, x + c_2\, x^2 / L, \qquad L = 10\ \mu m$$

`g` [-] and `c2` [-], null values 0. No extra state; acts on the measurement in both
experiments. A pure gain error is nearly a rescaling of $d_{33}$ in the fixed-body rig;
the stepping recordings (whose friction levels do not scale) tell the two apart.
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp
from jaxtyping import Array, Float

from .._model import AbstractEffect

L_REF = 1e-5  # [m]


class SensorGain(AbstractEffect):
    """Sensor reading (1 + g) x + c2 x^2 / 10 um (g = c2 = 0: an exact sensor)."""

    g: Float[Array, ""]
    c2: Float[Array, ""]

    name: ClassVar[str] = "sensor_gain"
    acts_on_fixed_body: ClassVar[bool] = True
    param_info: ClassVar[dict] = {"g": ("linear", 0.02), "c2": ("linear", 0.02)}
    probe: ClassVar[dict] = {"g": 0.01, "c2": 0.01}
    units: ClassVar[dict] = {"g": "-", "c2": "-"}

    def __init__(self, g=0.0, c2=0.0):
        self.g = jnp.asarray(g, dtype=float)
        self.c2 = jnp.asarray(c2, dtype=float)

    def measure(self, t, x, y, ye, params):
        return (1.0 + self.g) * x + self.c2 * x**2 / L_REF

    def report(self) -> dict[str, float]:
        return {"g": float(self.g), "c2": float(self.c2)}
