r"""`preload_spring`: a restoring force proportional to the main body's position.

$$m_1 \ddot x_1 = \dots - k_s x_1$$

`k_s` [N/m], null value 0. No extra state; stepping only. Its signature: the step
shrinks as the body travels, in both directions, until the spring force matches the
friction the drive can overcome.
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp
from jaxtyping import Array, Float

from .._model import AbstractEffect


class PreloadSpring(AbstractEffect):
    """A spring `k_s` [N/m] pulling the main body back to x1 = 0 (0 = none)."""

    k_s: Float[Array, ""]

    name: ClassVar[str] = "preload_spring"
    param_info: ClassVar[dict] = {"k_s": ("linear", 5e3)}
    probe: ClassVar[dict] = {"k_s": 2e3}
    units: ClassVar[dict] = {"k_s": "N/m"}

    def __init__(self, k_s=0.0):
        self.k_s = jnp.asarray(k_s, dtype=float)

    def forces(self, t, y, ye, V, params):
        return -self.k_s * y[0], 0.0

    def report(self) -> dict[str, float]:
        return {"k_s": float(self.k_s)}
