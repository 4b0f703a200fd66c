r"""`mount_compliance`: the track is not rigid; it moves on a spring.

The track (compliance `C` = 1/k_t, resonance `f_t`, damping ratio `zeta`) carries the
friction's reaction; the friction acts on the sliding velocity $v_1 - v_t$:

$$\ddot x_t = \omega_t^2\,(C\,F_f(z, v_1 - v_t) - x_t) - 2\zeta\omega_t \dot x_t,
  \qquad \omega_t = 2\pi f_t = 1/\sqrt{m_t C}$$

(the track's mass $m_t$ [kg] is derived: $m_t = 1/(\omega_t^2 C)$). `C` [m/N], null
value 0 (a rigid track: $x_t \equiv 0$); `f_t` [Hz] and `zeta` [-] are shape
parameters (defaults 2 kHz, 0.1), fitted with `C`: a mount's resonance and how long
it rings are what its records show, and no drawing gives them. The score test tries
the resonance over 250 Hz - 8 kHz (`probe_shapes`): at a compliance small enough
for a derivative the response's shape is set by `f_t` and `zeta` alone, and a
resonance three times the drive frequency looks nothing like one at ten. Two extra
states $(x_t, v_t)$. The sensor is fixed to the ground and reads $x_1$. Stepping only.
"""

from __future__ import annotations

import math
from typing import ClassVar

import jax.numpy as jnp
from jaxtyping import Array, Float

from .._model import AbstractEffect
from .._vector_field import friction_rates

#: resonances [Hz] and damping ratios at which the score test takes the compliance's
#: column: a flexure or a stage on its bearings rings from a few hundred Hz to ~10 kHz
SHAPE_F = (250.0, 500.0, 1000.0, 2000.0, 4000.0, 8000.0)
ZETAS = (0.05, 0.3)


class MountCompliance(AbstractEffect):
    """A compliant track: compliance `C` [m/N] (0 = rigid), resonance `f_t` [Hz], damping
    ratio `zeta`. ``MountCompliance(C, m_t=...)`` gives the resonance by the track's mass."""

    C: Float[Array, ""]
    f_t: Float[Array, ""]
    zeta: Float[Array, ""]

    name: ClassVar[str] = "mount_compliance"
    n_states: ClassVar[int] = 2
    state_scale: ClassVar[tuple[float, ...]] = (1e-7, 1e-4)
    param_info: ClassVar[dict] = {
        "C": ("log", 1e-7),
        "f_t": ("log", 2000.0),
        "zeta": ("log", 0.1),
    }
    probe: ClassVar[dict] = {"C": 3e-8}
    probe_shapes: ClassVar[tuple] = tuple({"f_t": f, "zeta": z} for f in SHAPE_F for z in ZETAS)
    fit_fields: ClassVar[tuple] = ("C", "f_t", "zeta")
    units: ClassVar[dict] = {"C": "m/N", "k_t": "N/m", "f_t": "Hz", "m_t": "kg", "zeta": "-"}

    def __init__(self, C=0.0, f_t=2000.0, zeta=0.1, *, m_t=None):
        self.C = jnp.asarray(C, dtype=float)
        if m_t is not None:  # the resonance of mass m_t on the spring 1/C
            f_t = 1.0 / (2 * math.pi * math.sqrt(float(m_t) * float(C)))
        self.f_t = jnp.asarray(f_t, dtype=float)
        self.zeta = jnp.asarray(zeta, dtype=float)

    @property
    def m_t(self):
        """The track's mass [kg], $1/(\\omega_t^2 C)$ (inf for a rigid track)."""
        w = 2 * jnp.pi * self.f_t
        return 1.0 / (w * w * self.C)

    def track_velocity(self, t, y, ye, params):
        return jnp.where(self.C > 0, ye[1], 0.0)

    def state_rates(self, t, y, ye, V, dt, dV, params):
        xt, vt = ye[0], ye[1]
        on = self.C > 0
        _, Ff = friction_rates(y[5], y[1] - vt, params)
        w = 2 * jnp.pi * self.f_t
        at = w * w * (self.C * Ff - xt) - 2.0 * self.zeta * w * vt
        return jnp.where(on, jnp.stack([vt * dt, at * dt]), jnp.zeros(2))

    def report(self) -> dict[str, float]:
        C = float(self.C)
        return {
            "C": C,
            "k_t": 1.0 / C if C > 0 else float("inf"),
            "f_t": float(self.f_t),
            "m_t": float(self.m_t) if C > 0 else float("inf"),
            "zeta": float(self.zeta),
        }
