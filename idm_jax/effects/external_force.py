r"""`external_force`: a constant force on the main body (inclined track, cable, load).

$$m_1 \ddot x_1 = \dots + F_{ext}$$

`F_ext` [N], positive forward; null value 0. No extra state; stepping only. A forward
force speeds forward steps and slows backward ones: the asymmetry between the two
directions is what tells it from a change of friction.
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp
from jaxtyping import Array, Float

from .._model import AbstractEffect


class ExternalForce(AbstractEffect):
    """A constant force `F_ext` [N] on the main body (0 = none)."""

    F_ext: Float[Array, ""]

    name: ClassVar[str] = "external_force"
    param_info: ClassVar[dict] = {"F_ext": ("linear", 0.05)}
    probe: ClassVar[dict] = {"F_ext": 0.02}
    units: ClassVar[dict] = {"F_ext": "N"}

    def __init__(self, F_ext=0.0):
        self.F_ext = jnp.asarray(F_ext, dtype=float)

    def forces(self, t, y, ye, V, params):
        return self.F_ext, 0.0

    def report(self) -> dict[str, float]:
        return {"F_ext": float(self.F_ext)}
