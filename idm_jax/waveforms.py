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

import abc
from typing import Literal, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._params import ParameterError

V_AMPLIFIER = 200.0  # the amplifier's output range is +-200 V (Section 4)
_TINY = 1e-300
_LOG_TINY = float(np.log(_TINY))
FAST_PHASE = 1.0 / 6.0  # share of a cycle's phase time given to the fast segment


class WaveformError(ParameterError):
    """A waveform parameter is outside its allowed range."""


class Drive(NamedTuple):
    """The drive at a phase time tau: physical time, dt/dtau, voltage, dV/dtau."""

    t: Float[Array, ""]
    dt: Float[Array, ""]
    V: Float[Array, ""]
    dV: Float[Array, ""]


def _pow(x, e):
    # x**e for x >= 0 with finite derivatives at x = 0 (in x and in e).
    return jnp.maximum(x, _TINY) ** e


def _fall_unit(sigma, p):
    """Unit superellipse fall in phase variable sigma in [0, 1].

    Returns (s, F): physical fraction s of the segment and F = (1 - s^p)^(1/p), both
    smooth in sigma with finite derivatives (see the module docstring).
    """
    # Clamp to [0, 1] with `where` (jnp.clip halves the derivative at the bounds).
    sigma = jnp.where(sigma < 0.0, 0.0, jnp.where(sigma > 1.0, 1.0, sigma))
    ge1 = p >= 1.0
    # Each branch sees an exponent from its own range ("double where"), so the branch
    # that is not selected has finite derivatives of every order used here.
    pa = jnp.where(ge1, p, 1.0)
    pb = jnp.where(ge1, 0.5, p)
    # p >= 1: s = 1 - w^p, F = w * q^(1/p), q = (1 - s^p) / (1 - s) in [1, p].
    w = 1.0 - sigma
    u = _pow(w, pa)
    s_a = 1.0 - u
    # 1 - s^p: via expm1/log1p while u = 1 - s is small (no cancellation), directly
    # otherwise (no log of zero at s = 0).
    small = u < 0.5
    u_s = jnp.where(small, u, 0.25)
    one_minus_sp = jnp.where(small, -jnp.expm1(pa * jnp.log1p(-u_s)), 1.0 - _pow(s_a, pa))
    big = u > 1e-200
    q = jnp.where(big, one_minus_sp / jnp.where(big, u, 1.0), pa)
    F_a = w * q ** (1.0 / pa)
    # p < 1: s = sigma^(1/p), F = (1 - sigma)^(1/p).
    s_b = _pow(sigma, 1.0 / pb)
    F_b = _pow(w, 1.0 / pb)
    return jnp.where(ge1, s_a, s_b), jnp.where(ge1, F_a, F_b)


def _fall_sigma_of_s(s, p):
    """Inverse of the phase map: sigma such that s(sigma) = s."""
    s = jnp.where(s < 0.0, 0.0, jnp.where(s > 1.0, 1.0, s))
    ge1 = p >= 1.0
    pa = jnp.where(ge1, p, 1.0)
    pb = jnp.where(ge1, 0.5, p)
    sig_a = 1.0 - _pow(1.0 - s, 1.0 / pa)
    sig_b = _pow(s, pb)
    return jnp.where(ge1, sig_a, sig_b)


def _once(*xs):
    """The arrays xs (same shape) behind one ``optimization_barrier``: XLA evaluates them
    once, in a kernel of their own, instead of fusing (and re-evaluating) their chain of
    transcendental functions into each consumer (measured in a 64-lane vmapped batch:
    0.44x the step time of the old 17-function fall, 0.86x without the barriers)."""
    out = jax.lax.optimization_barrier(jnp.stack(xs))
    return tuple(out[i] for i in range(len(xs)))


@jax.custom_jvp
def _one_minus(value, x):
    """``value`` (= 1 - x, computed more accurately elsewhere), differentiated as 1 - x."""
    return value


@_one_minus.defjvp
def _one_minus_jvp(primals, tangents):
    return _one_minus(*primals), -tangents[1]


@jax.custom_jvp
def _exp_neg(value, x):
    """``value`` (= exp(-x), computed as a quotient), differentiated as exp(-x)."""
    return value


@_exp_neg.defjvp
def _exp_neg_jvp(primals, tangents):
    out = _exp_neg(*primals)
    return out, -out * tangents[1]


def _closed_fall(sigma, p: float):
    """(s, ds/dsigma, F, dF/dsigma) of the fall for an exact p = 2 (ellipse) or p = 1
    (triangle): the values of :func:`_fall_with_rates` in closed form (to round-off),
    used when p is a compile-time constant (idm_jax._fold).

    - p = 2: w = 1 - sigma, s = 1 - w^2, F = (1 - s^2)^(1/2) = w sqrt(2 - w^2),
      ds = 2 w, dF = -2 s / sqrt(2 - w^2);
    - p = 1: s = sigma, F = 1 - sigma, ds = 1, dF = -1.
    """
    inside = (sigma >= 0.0) & (sigma <= 1.0)
    sigma = jnp.where(sigma < 0.0, 0.0, jnp.where(sigma > 1.0, 1.0, sigma))
    z = jnp.where(inside, 1.0, 0.0)  # the clamped (constant) region has zero rates
    w = 1.0 - sigma
    if p == 1.0:
        return sigma, z, w, -z
    u = w * w
    r = jnp.sqrt(2.0 - u)
    s = 1.0 - u
    return s, 2.0 * z * w, w * r, -2.0 * z * s / r


def _fall_with_rates(sigma, p):
    """(s, ds/dsigma, F, dF/dsigma) of :func:`_fall_unit`, with the rates in closed form.

    The same values as ``jax.jvp`` of :func:`_fall_unit` (to round-off; and exact at the
    segment ends, where the jvp of the clamps gave 0 for the triangle). This runs in
    every stage of every solver step, so it evaluates 8 transcendental functions, each
    once: the p >= 1 and p < 1 forms share one chain (a ``where`` selects the
    *arguments*, never between two evaluated branches), every power is an exp of a
    shared log, and with a = p (p >= 1) or 1/p (p < 1):

    - p >= 1: u = w^p (w = 1 - sigma), s = 1 - u, ds = a w^(a-1); with L = log s
      = log1p(-u), 1 - s^p = -expm1(a L), q = (1 - s^p)/u in [1, p], F = w q^(1/a),
      dF = -a s^(a-1) q^(1/a) / q;
    - p < 1: s = sigma^a, ds = a sigma^(a-1); with L = log w = log1p(-sigma),
      F = w w^(a-1), dF = -a w^(a-1) (q = 1).

    A zero base (sigma = 0 or 1) is read as _TINY (log _TINY, a constant), as in
    :func:`_pow`: every value and every derivative (in sigma and p) is finite there.
    (benchmarks/profile_step.py --check compares this with the earlier 17-function
    form.) The kernel boundaries are chosen with :func:`_once`; 1/q is computed as
    u/(1 - s^p) (a second use of q would make XLA split the chain on its own) and
    differentiated as exp(-log q), consistently with q^(1/p) = exp(log q / p).
    """
    if isinstance(p, float) and p in (1.0, 2.0):  # folded into the solve (idm_jax._fold)
        return _closed_fall(sigma, p)
    inside = (sigma >= 0.0) & (sigma <= 1.0)
    sigma = jnp.where(sigma < 0.0, 0.0, jnp.where(sigma > 1.0, 1.0, sigma))
    ge1 = p >= 1.0
    a = jnp.where(ge1, p, 1.0 / jnp.where(ge1, 1.0, p))
    w = 1.0 - sigma
    # x1^a and x1^(a-1), x1 = w (p >= 1) or sigma (p < 1)
    x1 = jnp.maximum(jnp.where(ge1, w, sigma), _TINY)
    l1 = jnp.log(x1)
    P1 = jnp.exp(a * l1)  # u (p >= 1) or s (p < 1)
    R1 = jnp.exp((a - 1.0) * l1)
    P1, R1 = _once(P1, R1)
    # L = log s (p >= 1) or log w (p < 1), both as a log1p; log _TINY where s or w is 0
    s_a = 1.0 - P1
    pos = jnp.where(ge1, s_a > 0.0, w > 0.0)
    L = jnp.where(pos, jnp.log1p(jnp.where(pos, jnp.where(ge1, -P1, -sigma), -0.5)), _LOG_TINY)
    (L,) = _once(L)
    R2 = jnp.exp((a - 1.0) * L)  # s^(p-1) (p >= 1) or w^(a-1) (p < 1)
    # 1 - s^p (p >= 1): the value from expm1, its derivatives from s^p = s s^(p-1) (the
    # jvp of expm1, (expm1(x) + 1) dx, loses them where s^p is below round-off)
    G = _one_minus(-jnp.expm1(a * L), jnp.where(pos, s_a, _TINY) * R2)
    R2, G = _once(R2, G)
    big = ge1 & (P1 > 1e-200)
    pa = jnp.where(ge1, a, 1.0)
    q = jnp.where(big, G / jnp.where(big, P1, 1.0), pa)
    lq = jnp.log(q)
    Q = jnp.exp(lq / a)  # q^(1/p); 1 for p < 1
    inv_q = _exp_neg(jnp.where(big, P1 / jnp.where(big, G, 1.0), 1.0 / pa), lq)  # 1/q
    z = jnp.where(inside, 1.0, 0.0)  # the clamped (constant) region has zero rates
    s = jnp.where(ge1, s_a, P1)
    F = jnp.where(ge1, w * Q, jnp.maximum(w, _TINY) * R2)
    return _once(s, z * a * R1, F, -z * a * R2 * Q * inv_q)


class AbstractWaveform(eqx.Module):
    """A drive voltage as a function of phase time (see the module docstring)."""

    @abc.abstractmethod
    def drive(self, tau: Float[ArrayLike, ""]) -> Drive:
        """Physical time, dt/dtau, voltage [V] and dV/dtau at phase time tau."""

    @abc.abstractmethod
    def tau_of_t(self, t: Float[ArrayLike, "..."]) -> Float[Array, "..."]:
        """Phase time at physical time t (the inverse of ``drive(tau).t``)."""

    @abc.abstractmethod
    def duration(self, cycles: int) -> Float[Array, ""]:
        """Physical (and phase) time of `cycles` periods [s]."""

    def tau_span(self, cycles: int) -> Float[Array, ""]:
        """Phase time at the end of `cycles` periods (the solver's t1)."""
        return self.duration(cycles)

    @abc.abstractmethod
    def corners(self, cycles: int) -> Float[Array, " k"]:
        """Phase times where dV/dtau jumps (the solver must step onto them)."""

    def corner_pattern(self):
        """(period, corners within one period) in phase time when the corners repeat
        with the drive (the solver then computes the next one instead of searching a
        table: :class:`idm_jax._clip.PeriodicCornerClip`); ``None`` otherwise."""
        return None

    def voltage(self, t: Float[ArrayLike, "..."]) -> Float[Array, "..."]:
        """Voltage [V] at physical times t."""
        tau = self.tau_of_t(jnp.asarray(t, dtype=float))
        return jnp.vectorize(lambda x: self.drive(x).V)(tau)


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


class Sampled(AbstractWaveform):
    """A piecewise-linear voltage through samples `(t_k, V_k)`.

    With ``periodic=True`` the samples are one period (``t[0]`` to ``t[-1] = t[0] + T``,
    ``V[-1]`` should equal ``V[0]``) repeated for any number of cycles; otherwise the
    samples are a whole recorded drive and `cycles` is ignored. Times are shifted so
    that the replay starts at 0. Phase time equals physical time; every sample is a
    corner for the solver.
    """

    t: Float[Array, " n"]
    V: Float[Array, " n"]
    periodic: bool = eqx.field(static=True, default=False)

    def __init__(self, t, V, periodic=False):
        t = np.asarray(t, dtype=float) if not isinstance(t, jax.core.Tracer) else t
        V = np.asarray(V, dtype=float) if not isinstance(V, jax.core.Tracer) else V
        if isinstance(t, np.ndarray):
            if t.ndim != 1 or t.shape != np.shape(V) or t.size < 2:
                raise WaveformError(
                    f"a sampled waveform needs two 1-D arrays of equal length >= 2, got "
                    f"t {t.shape} and V {np.shape(V)}"
                )
            if not np.all(np.isfinite(t)) or not np.all(np.isfinite(V)):
                raise WaveformError("the sampled waveform holds NaN or inf")
            if np.any(np.diff(t) <= 0):
                i = int(np.argmax(np.diff(t) <= 0))
                raise WaveformError(
                    f"time must be strictly increasing, but t[{i + 1}] = {t[i + 1]} <= "
                    f"t[{i}] = {t[i]}: sort the samples or drop duplicates"
                )
            if np.max(np.abs(V)) > V_AMPLIFIER:
                raise WaveformError(
                    f"|V| reaches {np.max(np.abs(V)):.4g} V, beyond the amplifier's "
                    f"+-{V_AMPLIFIER:g} V (is V in the right unit?)"
                )
            t = t - t[0]  # phase time starts at 0: replay from the first sample
        self.t = jnp.asarray(t, dtype=float)
        self.V = jnp.asarray(V, dtype=float)
        self.periodic = periodic

    @property
    def period(self):
        return self.t[-1] - self.t[0]

    def duration(self, cycles):
        return cycles * self.period if self.periodic else self.t[-1] - self.t[0]

    def corner_pattern(self):
        return (self.period, self.t[:-1]) if self.periodic else None

    def corners(self, cycles):
        if not self.periodic:
            return self.t
        k = jnp.arange(cycles, dtype=float)[:, None] * self.period
        return jnp.concatenate([(k + self.t[None, :-1]).ravel(), cycles * self.period[None]])

    def _local(self, tau):
        if self.periodic:
            k = jnp.floor(tau / self.period)
            return tau - k * self.period, k * self.period
        return tau, 0.0

    def drive(self, tau):
        tau = jnp.asarray(tau, dtype=float)
        phi, _ = self._local(tau)
        i = jnp.clip(jnp.searchsorted(self.t, phi, side="right") - 1, 0, self.t.size - 2)
        t0, t1 = self.t[i], self.t[i + 1]
        slope = (self.V[i + 1] - self.V[i]) / (t1 - t0)
        V = self.V[i] + slope * (phi - t0)
        return Drive(tau, jnp.ones_like(tau), V, slope)

    def tau_of_t(self, t):
        return jnp.asarray(t, dtype=float)

    def voltage(self, t):
        t = jnp.asarray(t, dtype=float)
        phi, _ = self._local(t)
        return jnp.interp(phi, self.t, self.V)


def sampled(t, V, periodic=False) -> Sampled:
    """A piecewise-linear waveform through samples (see :class:`Sampled`)."""
    return Sampled(t, V, periodic=periodic)


#: Width of a held sample's edge, as a fraction of the sampling interval (see :class:`Held`).
HOLD_EDGE = 0.125
#: Largest deviation of the sample times from a uniform grid that :func:`held` accepts
#: for its O(1) index (as a fraction of the interval); beyond it, a table of knots.
HOLD_UNIFORM = 1e-6


class Held(AbstractWaveform):
    r"""The command as a DA converter holds it: a staircase through uniform samples.

    $V(t) = V_k$ on $[t_k, t_{k+1})$, $t_k = k\,\Delta t$ (zero-order hold), each jump
    replaced by a linear edge of width ``edge * dt`` *centred* on $t_k$, so that the
    staircase's timing is exact to second order in the edge width: with the default
    1/8, a 7.1 kHz PE mode sampled at 100 kHz responds within 0.05 nm (fixed body) and
    0.3 nm (stepping, 15 cycles) of an exactly held drive (``tests/test_drive_hold.py``).
    The Bouc-Wen state is rate independent, so along an edge it follows the jump
    exactly. Phase time equals physical time (from the first sample); the sample index
    is computed, not searched.

    Against :func:`sampled` (linear interpolation between the samples) the hold delays
    the command by half a sample on average: 5 us at 100 kHz, 1 V on a 0.2 V/us ramp,
    ~0.12 um of free stroke.
    """

    V: Float[Array, " n"]
    dt: Float[Array, ""]
    edge: float = eqx.field(static=True, default=HOLD_EDGE)

    def drive(self, tau):
        tau = jnp.asarray(tau, dtype=float)
        n = self.V.shape[0]
        e = self.edge * self.dt
        k = jnp.clip(jnp.round(tau / self.dt), 1, n - 1).astype(int)
        u = (tau - (k * self.dt - 0.5 * e)) / e
        V0, V1 = self.V[k - 1], self.V[k]
        inside = (u > 0.0) & (u < 1.0)
        V = V0 + jnp.clip(u, 0.0, 1.0) * (V1 - V0)
        dV = jnp.where(inside, (V1 - V0) / e, 0.0)
        return Drive(tau, jnp.ones_like(tau), V, dV)

    def tau_of_t(self, t):
        return jnp.asarray(t, dtype=float)

    def duration(self, cycles):
        return (self.V.shape[0] - 1) * self.dt

    def corners(self, cycles):
        k = jnp.arange(1, self.V.shape[0], dtype=float) * self.dt
        e = 0.5 * self.edge * self.dt
        return jnp.concatenate([jnp.stack([k - e, k + e], axis=1).ravel(), self.duration(1)[None]])

    def voltage(self, t):
        return jax.vmap(lambda x: self.drive(x).V)(jnp.ravel(jnp.asarray(t, float))).reshape(
            jnp.shape(t)
        )


def held(t, V, edge: float = HOLD_EDGE) -> AbstractWaveform:
    """The `V` samples at times `t` as a DA converter holds them (see :class:`Held`).

    Uniform sampling (the usual case) gives a :class:`Held`; non-uniform sample times
    the same staircase as a :class:`Sampled` table of knots.
    """
    t = np.asarray(t, dtype=float)
    V = np.asarray(V, dtype=float)
    if t.ndim != 1 or t.shape != V.shape or t.size < 2:
        raise WaveformError(
            f"a held waveform needs two 1-D arrays of equal length >= 2, got "
            f"t {t.shape} and V {V.shape}"
        )
    if not 0.0 < edge < 1.0:
        raise WaveformError(f"edge = {edge!r} must lie in (0, 1) (a fraction of a sample)")
    dt = np.diff(t)
    if np.any(~np.isfinite(dt)) or np.any(dt <= 0):
        raise WaveformError("time must be finite and strictly increasing for a held drive")
    if not np.all(np.isfinite(V)) or np.max(np.abs(V)) > V_AMPLIFIER:
        raise WaveformError(
            f"the held command holds NaN/inf or leaves the amplifier's +-{V_AMPLIFIER:g} V"
        )
    h = (t[-1] - t[0]) / (t.size - 1)
    if np.max(np.abs((t - t[0]) - h * np.arange(t.size))) <= HOLD_UNIFORM * h:
        return Held(V=jnp.asarray(V), dt=jnp.asarray(h), edge=float(edge))
    half = 0.5 * edge * np.minimum(dt[:-1], dt[1:]) if t.size > 2 else np.zeros(0)
    tk = np.stack([t[1:-1] - half, t[1:-1] + half], axis=1).ravel()
    Vk = np.stack([V[:-2], V[1:-1]], axis=1).ravel()
    return Sampled(np.concatenate([[t[0]], tk, [t[-1]]]), np.concatenate([[V[0]], Vk, [V[-2]]]))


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
