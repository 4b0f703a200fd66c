r"""`friction_position_dependence`: friction that varies along the track.

The normal load (and so both friction levels $F_s = \mu_s N$, $F_c = \mu_k N$) follows
a profile in the main body's position: a quadratic trend in $\xi = x_1 / L$ ($L$ =
10 um) and a waviness of the track, a sinusoid of wavelength $\lambda$:

$$N(x_1) = N\,\max\!\left(1 + a_1 \xi + a_2 \xi^2
  + b_s \sin\tfrac{2\pi x_1}{\lambda} + b_c \cos\tfrac{2\pi x_1}{\lambda},\; 0.05\right)$$

`a1`, `a2`, `b_s`, `b_c` [-], null values 0; `lam` [m] is a shape parameter (default
8 um), fitted with them. A ground or lapped track has a waviness of a few um to tens of
um; over a travel short against $\lambda$ the sinusoid is a trend, and over a long one
the quadratic alone cannot follow it. The score test tries $\lambda$ from 1.5 to 24 um
(`probe_shapes`). No extra state; stepping only. A gradient makes the steps grow or
shrink steadily along the track, direction-independently in position (unlike an
external force, which depends on the direction of motion).
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._model import AbstractEffect

L_REF = 1e-5  # [m]
#: wavelengths [m] at which the score test takes the waviness's columns (a factor 2
#: apart: the fit refines the one it starts from)
SHAPE_LAM = (1.5e-6, 3e-6, 6e-6, 12e-6, 24e-6)


class FrictionPositionDependence(AbstractEffect):
    """Friction scaled by ``1 + a1 xi + a2 xi^2 + b_s sin(2 pi x1/lam) + b_c cos(...)``
    with ``xi = x1/10um`` (all 0 = uniform track)."""

    a1: Float[Array, ""]
    a2: Float[Array, ""]
    b_s: Float[Array, ""]
    b_c: Float[Array, ""]
    lam: Float[Array, ""]

    name: ClassVar[str] = "friction_position_dependence"
    param_info: ClassVar[dict] = {
        "a1": ("linear", 0.1),
        "a2": ("linear", 0.1),
        "b_s": ("linear", 0.1),
        "b_c": ("linear", 0.1),
        "lam": ("log", 8e-6),
    }
    probe: ClassVar[dict] = {"a1": 0.05, "a2": 0.05, "b_s": 0.05, "b_c": 0.05}
    probe_shapes: ClassVar[tuple] = tuple({"lam": lam} for lam in SHAPE_LAM)
    fit_fields: ClassVar[tuple] = ("a1", "a2", "b_s", "b_c", "lam")
    units: ClassVar[dict] = {"a1": "-", "a2": "-", "b_s": "-", "b_c": "-", "lam": "m"}

    def __init__(self, a1=0.0, a2=0.0, b_s=0.0, b_c=0.0, lam=8e-6):
        self.a1 = jnp.asarray(a1, dtype=float)
        self.a2 = jnp.asarray(a2, dtype=float)
        self.b_s = jnp.asarray(b_s, dtype=float)
        self.b_c = jnp.asarray(b_c, dtype=float)
        self.lam = jnp.asarray(lam, dtype=float)

    def factor(self, x1):
        xi = x1 / L_REF
        k = 2 * jnp.pi / self.lam
        wave = self.b_s * jnp.sin(k * x1) + self.b_c * jnp.cos(k * x1)
        return jnp.maximum(1.0 + self.a1 * xi + self.a2 * xi**2 + wave, 0.05)

    def modify_params(self, t, y, ye, V, params):
        return eqx.tree_at(lambda p: p.N, params, params.N * self.factor(y[0]))

    def report(self) -> dict[str, float]:
        return {
            "a1": float(self.a1),
            "a2": float(self.a2),
            "b_s": float(self.b_s),
            "b_c": float(self.b_c),
            "lam": float(self.lam),
        }
