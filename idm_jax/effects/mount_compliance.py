r"""`mount_compliance`: the track is not rigid; it moves on a spring.

The track (mass `m_t`, compliance `C` = 1/k_t, damping ratio `zeta`) carries the
friction's reaction; the friction acts on the sliding velocity $v_1 - v_t$:

$$m_t \ddot x_t = F_f(z, v_1 - v_t) - x_t / C - c_t \dot x_t,
  \qquad c_t = 2\zeta\sqrt{m_t / C}$$

`C` [m/N], null value 0 (a rigid track: $x_t \equiv 0$); `m_t` [kg] and `zeta` [-]
are shape parameters (defaults 0.2 kg, 0.1), fitted with `C`: a mount's resonance is
set by its mass and stiffness, and how long it rings by its damping, which no drawing
gives. Two extra states $(x_t, v_t)$. The sensor is fixed to the ground and reads
$x_1$. Stepping only.
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp
from jaxtyping import Array, Float

from .._model import AbstractEffect
from .._vector_field import friction_rates

C_MIN = 1e-10  # [m/N]: stiffer than 1e10 N/m is rigid for this model's time scales


class MountCompliance(AbstractEffect):
    """A compliant track: compliance `C` [m/N] (0 = rigid), mass `m_t`, damping `zeta`."""

    C: Float[Array, ""]
    m_t: Float[Array, ""]
    zeta: Float[Array, ""]

    name: ClassVar[str] = "mount_compliance"
    n_states: ClassVar[int] = 2
    state_scale: ClassVar[tuple[float, ...]] = (1e-7, 1e-4)
    param_info: ClassVar[dict] = {"C": ("log", 1e-7), "m_t": ("log", 0.2), "zeta": ("log", 0.1)}
    probe: ClassVar[dict] = {"C": 3e-8}
    fit_fields: ClassVar[tuple] = ("C", "m_t", "zeta")
    units: ClassVar[dict] = {"C": "m/N", "k_t": "N/m", "m_t": "kg", "zeta": "-"}

    def __init__(self, C=0.0, m_t=0.2, zeta=0.1):
        self.C = jnp.asarray(C, dtype=float)
        self.m_t = jnp.asarray(m_t, dtype=float)
        self.zeta = jnp.asarray(zeta, dtype=float)

    def track_velocity(self, t, y, ye, params):
        return jnp.where(self.C > 0, ye[1], 0.0)

    def state_rates(self, t, y, ye, V, dt, dV, params):
        xt, vt = ye[0], ye[1]
        on = self.C > 0
        C = jnp.maximum(self.C, C_MIN)
        _, Ff = friction_rates(y[5], y[1] - vt, params)
        k = 1.0 / C
        c = 2.0 * self.zeta * jnp.sqrt(k * self.m_t)
        at = (Ff - k * xt - c * vt) / self.m_t
        return jnp.where(on, jnp.stack([vt * dt, at * dt]), jnp.zeros(2))

    def report(self) -> dict[str, float]:
        C = float(self.C)
        return {
            "C": C,
            "k_t": 1.0 / C if C > 0 else float("inf"),
            "m_t": float(self.m_t),
            "zeta": float(self.zeta),
        }
