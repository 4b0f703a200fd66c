r"""`rate_dependent_hysteresis`: hysteresis whose strength grows with the voltage rate.

The Bouc-Wen increment is scaled by a saturating function of the rate $|\dot V|$:

$$dh = \left(1 + k_r \frac{|\dot V|}{|\dot V| + \dot V_{ref}}\right) dh_{BW}$$

`k_r` [-], null value 0 (the rate-independent law of eq. 3); $\dot V_{ref}$ = 1e5 V/s
(100 V in 1 ms). The saturation keeps the increment finite at the ellipse's vertical
end. It acts in both experiments; with no Bouc-Wen hysteresis (alpha = 0) it does
nothing, as it should.
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp
from jaxtyping import Array, Float

from .._model import AbstractEffect

VDOT_REF = 1e5  # [V/s]


class RateDependentHysteresis(AbstractEffect):
    """Bouc-Wen increment times 1 + k_r |V'| / (|V'| + 1e5 V/s) (k_r = 0: rate independent)."""

    k_r: Float[Array, ""]

    name: ClassVar[str] = "rate_dependent_hysteresis"
    acts_on_fixed_body: ClassVar[bool] = True
    param_info: ClassVar[dict] = {"k_r": ("linear", 0.5)}
    probe: ClassVar[dict] = {"k_r": 0.3}
    units: ClassVar[dict] = {"k_r": "-"}

    def __init__(self, k_r=0.0):
        self.k_r = jnp.asarray(k_r, dtype=float)

    def hysteresis_increment(self, t, h, ye, dt, dV, dh, params):
        a = jnp.abs(dV)  # written for the step (dt, dV): finite where dV/dt is not
        s = a / (a + VDOT_REF * jnp.abs(dt) + 1e-300)
        return dh * (1.0 + self.k_r * s)

    def report(self) -> dict[str, float]:
        return {"k_r": float(self.k_r)}
