r"""Drive waveforms: the superellipse family (triangle p = 1, ellipse p = 2), forward
and backward, and sampled waveforms replayed from a recording or a one-period table.

Forward, one period ($T$ = 3 ms, rise $t_r$ = 0.5 ms, amplitude $V_{max}$ = 100 V):

$$V = V_{max}\, t/t_r \quad (0 \le t < t_r), \qquad
  V = V_{max} (1 - s^p)^{1/p},\; s = \frac{t - t_r}{T - t_r} \quad (t_r \le t < T).$$

Backward is the voltage mirror, shifted to start at 0 V:
$V_b(t) = V_{max} - V_f(t + t_r)$ — a slow extension along the mirrored shape, then a
fast contraction in $t_r$ (time reversal would *not* reverse an ellipse drive).

**Phase time.** The quarter ellipse has an infinite slope at its end (and every $p > 1$
does; $p < 1$ at its start). Each waveform therefore maps a *phase time* $\tau$ (the
variable the solver integrates in) to physical time $t(\tau)$ and voltage $V(\tau)$,
with $t$ and $\tau$ equal at every corner of the waveform. On the curved segment
$\sigma = (\tau - \tau_0)/D$ and $s = 1 - (1 - \sigma)^p$ for $p \ge 1$
($s = \sigma^{1/p}$ for $p < 1$): then $dt/d\tau$ and $dV/d\tau$ are both finite and
smooth, and the path $V(t)$ is exactly the one above. Since the Bouc-Wen law is rate
independent and the mechanics are multiplied by $dt/d\tau$, the solution is exact; only
the solver's steps are placed differently (denser where the voltage is steep).
"""

from __future__ import annotations

from typing import Literal

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._waveform_base import (
    V_AMPLIFIER as V_AMPLIFIER,
    AbstractWaveform as AbstractWaveform,
    Drive as Drive,
    WaveformError as WaveformError,
)
from ._waveform_fall import (
    _TINY as _TINY,  # benchmarks/profile_step.py
    _fall_sigma_of_s,
    _fall_with_rates as _fall_with_rates,  # tests/test_fold.py, benchmarks/profile_step.py
)
from ._waveform_sampled import (
    HOLD_EDGE as HOLD_EDGE,
    HOLD_UNIFORM as HOLD_UNIFORM,
    Held as Held,
    Sampled as Sampled,
    held as held,
    sampled as sampled,
)

FAST_PHASE = 1.0 / 6.0  # share of a cycle's phase time given to the fast segment


class Superellipse(AbstractWaveform):
    r"""The superellipse drive (docs/model.md): a linear rise in $t_r$ and the fall
    $V_{max}(1 - s^p)^{1/p}$ (forward), or its voltage mirror (backward).

    `V_max` [V], `T` [s], `t_r` [s] and `p` [-] are differentiable leaves;
    `direction` is ``"forward"`` or ``"backward"``.

    Phase time is counted in cycles: cycle k spans $\tau \in [k, k+1)$ and the fast
    segment always takes the fraction :data:`FAST_PHASE` of it, whatever `t_r` and `T`.
    The corners therefore sit at fixed phase times, and every parameter (`t_r`, `T`,
    `p`, `V_max`) enters only through the smooth maps $t(\tau)$ and $V(\tau)$ — which
    keeps the derivative of the discrete solution equal to the derivative of the
    solution (a corner that moved with `t_r` would drag the solver's mesh with it).
    """

    V_max: Float[Array, ""]
    T: Float[Array, ""]
    t_r: Float[Array, ""]
    p: Float[Array, ""]
    direction: Literal["forward", "backward"] = eqx.field(static=True, default="forward")

    def __init__(self, V_max=100.0, T=3e-3, t_r=5e-4, p=2.0, direction="forward"):
        if direction not in ("forward", "backward"):
            raise WaveformError(f"direction must be 'forward' or 'backward', got {direction!r}")
        self.V_max = jnp.asarray(V_max, dtype=float)
        self.T = jnp.asarray(T, dtype=float)
        self.t_r = jnp.asarray(t_r, dtype=float)
        self.p = jnp.asarray(p, dtype=float)
        self.direction = direction

    def __check_init__(self):
        try:
            V_max, T, t_r, p = (np.asarray(x) for x in (self.V_max, self.T, self.t_r, self.p))
        except Exception:  # traced: checked by the caller
            return
        if np.any(~np.isfinite(T)) or np.any(T <= 0):
            raise WaveformError(f"period T = {T} s must be positive")
        if np.any(t_r <= 0) or np.any(t_r >= T):
            raise WaveformError(f"rise time t_r = {t_r} s must satisfy 0 < t_r < T = {T} s")
        if np.any(np.abs(V_max) > V_AMPLIFIER):
            raise WaveformError(
                f"amplitude V_max = {V_max} V is beyond the amplifier's +-{V_AMPLIFIER:g} V"
            )
        if np.any(p <= 0):
            raise WaveformError(f"superellipse exponent p = {p} must be positive")

    @property
    def period(self):
        return self.T

    def duration(self, cycles):
        return cycles * self.T

    def tau_span(self, cycles):
        return jnp.asarray(float(cycles))

    def _slow(self):
        return self.T - self.t_r

    def corners(self, cycles):
        k = np.arange(cycles + 1, dtype=float)
        inner = k[:-1] + self.corner_pattern()[1][1]
        return jnp.asarray(np.sort(np.concatenate([k, inner])))

    def corner_pattern(self):
        inner = FAST_PHASE if self.direction == "forward" else 1.0 - FAST_PHASE
        return 1.0, np.array([0.0, inner])

    def drive(self, tau):
        T, t_r, a, rho = self.T, self.t_r, self._slow(), FAST_PHASE
        tau = jnp.asarray(tau, dtype=float)
        k = jnp.floor(tau)
        phi = tau - k
        one = jnp.ones_like(phi)
        if self.direction == "forward":
            in_fast = phi < rho
            psi = phi / rho
            fast = Drive(
                k * T + t_r * psi, t_r / rho * one, self.V_max * psi, self.V_max / rho * one
            )
            s, ds, F, dF = _fall_with_rates((phi - rho) / (1.0 - rho), self.p)
            slow = Drive(
                k * T + t_r + a * s,
                a * ds / (1.0 - rho),
                self.V_max * F,
                self.V_max * dF / (1.0 - rho),
            )
        else:
            in_fast = phi >= 1.0 - rho
            psi = (phi - (1.0 - rho)) / rho
            fast = Drive(
                k * T + a + t_r * psi,
                t_r / rho * one,
                self.V_max * (1.0 - psi),
                -self.V_max / rho * one,
            )
            s, ds, F, dF = _fall_with_rates(phi / (1.0 - rho), self.p)
            slow = Drive(
                k * T + a * s,
                a * ds / (1.0 - rho),
                self.V_max * (1.0 - F),
                -self.V_max * dF / (1.0 - rho),
            )
        return Drive(*(jnp.where(in_fast, f, sl) for f, sl in zip(fast, slow)))

    def tau_of_t(self, t):
        T, t_r, a, rho = self.T, self.t_r, self._slow(), FAST_PHASE
        t = jnp.asarray(t, dtype=float)
        k = jnp.floor(t / T)
        phi = t - k * T
        if self.direction == "forward":
            in_fast = phi < t_r
            fast = k + rho * phi / t_r
            slow = k + rho + (1.0 - rho) * _fall_sigma_of_s((phi - t_r) / a, self.p)
        else:
            in_fast = phi >= a
            fast = k + 1.0 - rho + rho * (phi - a) / t_r
            slow = k + (1.0 - rho) * _fall_sigma_of_s(phi / a, self.p)
        return jnp.where(in_fast, fast, slow)


def superellipse(p=2.0, direction="forward", V_max=100.0, T=3e-3, t_r=5e-4) -> Superellipse:
    """The superellipse drive with exponent `p` (defaults: the paper's ellipse)."""
    return Superellipse(V_max=V_max, T=T, t_r=t_r, p=p, direction=direction)


def ellipse(direction="forward", V_max=100.0, T=3e-3, t_r=5e-4) -> Superellipse:
    """The paper's designed drive (Fig. 8a): a linear rise and a quarter ellipse (p = 2)."""
    return Superellipse(V_max=V_max, T=T, t_r=t_r, p=2.0, direction=direction)


def triangle(direction="forward", V_max=100.0, T=3e-3, t_r=5e-4) -> Superellipse:
    """The triangular drive of Fig. 9 (p = 1): the same rise, then a straight fall."""
    return Superellipse(V_max=V_max, T=T, t_r=t_r, p=1.0, direction=direction)


__all__ = [
    "AbstractWaveform",
    "Drive",
    "Held",
    "Sampled",
    "Superellipse",
    "WaveformError",
    "V_AMPLIFIER",
    "ellipse",
    "held",
    "sampled",
    "superellipse",
    "triangle",
]
