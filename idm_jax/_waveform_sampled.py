"""Sampled drives: a piecewise-linear replay of samples (:class:`Sampled`) and the
zero-order hold of a DA converter (:class:`Held`, built by :func:`held`)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._waveform_base import V_AMPLIFIER, AbstractWaveform, Drive, WaveformError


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

    def __init__(self, t, V, periodic=False, v_limit: float = V_AMPLIFIER):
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
            if np.max(np.abs(V)) > v_limit:
                raise WaveformError(
                    f"|V| reaches {np.max(np.abs(V)):.4g} V, beyond the amplifier's "
                    f"+-{v_limit:g} V (is V in the right unit? another amplifier: v_limit=)"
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


def sampled(t, V, periodic=False, v_limit: float = V_AMPLIFIER) -> Sampled:
    """A piecewise-linear waveform through samples (see :class:`Sampled`); `v_limit` [V]
    the amplifier's range the samples must stay in (default the paper's +-200 V)."""
    return Sampled(t, V, periodic=periodic, v_limit=v_limit)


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


def held(t, V, edge: float = HOLD_EDGE, v_limit: float = V_AMPLIFIER) -> AbstractWaveform:
    """The `V` samples at times `t` as a DA converter holds them (see :class:`Held`);
    `v_limit` [V] the amplifier's range (default the paper's +-200 V).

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
    if not np.all(np.isfinite(V)) or np.max(np.abs(V)) > v_limit:
        raise WaveformError(
            f"the held command holds NaN/inf or leaves the amplifier's +-{v_limit:g} V "
            f"(another amplifier: v_limit=)"
        )
    h = (t[-1] - t[0]) / (t.size - 1)
    if np.max(np.abs((t - t[0]) - h * np.arange(t.size))) <= HOLD_UNIFORM * h:
        return Held(V=jnp.asarray(V), dt=jnp.asarray(h), edge=float(edge))
    half = 0.5 * edge * np.minimum(dt[:-1], dt[1:]) if t.size > 2 else np.zeros(0)
    tk = np.stack([t[1:-1] - half, t[1:-1] + half], axis=1).ravel()
    Vk = np.stack([V[:-2], V[1:-1]], axis=1).ravel()
    return Sampled(
        np.concatenate([[t[0]], tk, [t[-1]]]),
        np.concatenate([[V[0]], Vk, [V[-2]]]),
        v_limit=v_limit,
    )
