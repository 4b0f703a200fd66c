r"""`normal_force_modulation`: the normal load, and so the friction, follows the PE force.

The weight hangs on the PE, so the force the PE exerts on the main body,
$F_{pe} = k_p (d_{33} V - h - (x_1 - x_2)) - c_p (v_1 - v_2)$, tilts it and changes
the normal load on the track:

$$N_{eff} = \max(N + \kappa\, F_{pe},\; 0.05\,N)$$

`kappa` [-], null value 0. No extra state; stepping only. Friction then differs
between the rapid extension (large $F_{pe}$) and the slow contraction.
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._model import AbstractEffect
from ._base import pe_force_internal


class NormalForceModulation(AbstractEffect):
    """Normal load N + kappa F_pe (kappa = 0: constant normal load)."""

    kappa: Float[Array, ""]

    name: ClassVar[str] = "normal_force_modulation"
    param_info: ClassVar[dict] = {"kappa": ("linear", 0.1)}
    probe: ClassVar[dict] = {"kappa": 0.05}
    units: ClassVar[dict] = {"kappa": "-"}

    def __init__(self, kappa=0.0):
        self.kappa = jnp.asarray(kappa, dtype=float)

    def modify_params(self, t, y, ye, V, params):
        N = jnp.maximum(params.N + self.kappa * pe_force_internal(y, V, params), 0.05 * params.N)
        return eqx.tree_at(lambda p: p.N, params, N)

    def report(self) -> dict[str, float]:
        return {"kappa": float(self.kappa)}
