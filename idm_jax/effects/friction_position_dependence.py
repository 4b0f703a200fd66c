r"""`friction_position_dependence`: friction that varies along the track.

The normal load (and so both friction levels $F_s = \mu_s N$, $F_c = \mu_k N$) follows
a quadratic profile in the main body's position, $\xi = x_1 / L$ with $L$ = 10 um:

$$N(x_1) = N\,\max\!\left(1 + a_1 \xi + a_2 \xi^2,\; 0.05\right)$$

`a1`, `a2` [-], null values 0. No extra state; stepping only. A gradient makes the
steps grow or shrink steadily along the track, direction-independently in position
(unlike an external force, which depends on the direction of motion).
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._model import AbstractEffect

L_REF = 1e-5  # [m]


class FrictionPositionDependence(AbstractEffect):
    """Friction scaled by `1 + a1 (x1/10um) + a2 (x1/10um)^2` (0, 0 = uniform track)."""

    a1: Float[Array, ""]
    a2: Float[Array, ""]

    name: ClassVar[str] = "friction_position_dependence"
    param_info: ClassVar[dict] = {"a1": ("linear", 0.1), "a2": ("linear", 0.1)}
    probe: ClassVar[dict] = {"a1": 0.05, "a2": 0.05}
    units: ClassVar[dict] = {"a1": "-", "a2": "-"}

    def __init__(self, a1=0.0, a2=0.0):
        self.a1 = jnp.asarray(a1, dtype=float)
        self.a2 = jnp.asarray(a2, dtype=float)

    def factor(self, x1):
        xi = x1 / L_REF
        return jnp.maximum(1.0 + self.a1 * xi + self.a2 * xi**2, 0.05)

    def modify_params(self, t, y, ye, V, params):
        return eqx.tree_at(lambda p: p.N, params, params.N * self.factor(y[0]))

    def report(self) -> dict[str, float]:
        return {"a1": float(self.a1), "a2": float(self.a2)}
