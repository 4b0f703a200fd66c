r"""A free-form smooth periodic drive: a truncated Fourier series.

$$V(t) = a_0 + \sum_{k=1}^{K} a_k \cos(2\pi k t/T) + b_k \sin(2\pi k t/T)$$

Every derivative is finite, so phase time equals physical time (`drive(tau).dt = 1`)
and the only corners the solver must step onto are the period boundaries. The
coefficients and the period are differentiable leaves; :func:`fourier_fit` projects
any waveform (e.g. the paper's ellipse) onto the first K harmonics, which is where
the free-form design family of :mod:`idm_jax.design` starts.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .waveforms import AbstractWaveform, Drive, WaveformError


class Fourier(AbstractWaveform):
    r"""A periodic drive $V(t) = a_0 + \sum_k a_k \cos(2\pi k t/T) + b_k \sin(2\pi k t/T)$.

    **Arguments:** `a0` [V], `a`, `b` [V] (K coefficients each), `T` [s].
    """

    a0: Float[Array, ""]
    a: Float[Array, " K"]
    b: Float[Array, " K"]
    T: Float[Array, ""]

    def __init__(self, a0, a, b, T=3e-3):
        self.a0 = jnp.asarray(a0, dtype=float)
        self.a = jnp.asarray(a, dtype=float)
        self.b = jnp.asarray(b, dtype=float)
        self.T = jnp.asarray(T, dtype=float)

    def __check_init__(self):
        if self.a.ndim != 1 or self.a.shape != self.b.shape or self.a.size < 1:
            raise WaveformError(
                f"Fourier needs two 1-D coefficient arrays of equal length K >= 1, got "
                f"a {self.a.shape} and b {self.b.shape}"
            )
        try:
            T = np.asarray(self.T)
        except Exception:  # traced
            return
        if not np.all(np.isfinite(T)) or np.any(T <= 0):
            raise WaveformError(f"period T = {T} s must be positive")

    @property
    def K(self) -> int:
        return int(self.a.shape[0])

    @property
    def period(self):
        return self.T

    def duration(self, cycles):
        return cycles * self.T

    def corners(self, cycles):
        return jnp.arange(cycles + 1, dtype=float) * self.T

    def corner_pattern(self):
        return self.T, jnp.zeros(1)

    def _omega(self):
        return 2.0 * jnp.pi * jnp.arange(1, self.K + 1, dtype=float) / self.T

    def derivatives(self, t: Float[ArrayLike, "..."], order: int = 0) -> Float[Array, "..."]:
        """The `order`-th time derivative of V at physical times t [V/s^order]."""
        t = jnp.asarray(t, dtype=float)
        w = self._omega()
        ph = t[..., None] * w
        # d^n/dt^n of cos(w t) is w^n cos(w t + n pi/2); same for sin.
        shift = order * jnp.pi / 2
        wn = w**order
        s = jnp.sum(wn * (self.a * jnp.cos(ph + shift) + self.b * jnp.sin(ph + shift)), axis=-1)
        return s + self.a0 if order == 0 else s

    def drive(self, tau):
        tau = jnp.asarray(tau, dtype=float)
        return Drive(tau, jnp.ones_like(tau), self.derivatives(tau, 0), self.derivatives(tau, 1))

    def tau_of_t(self, t):
        return jnp.asarray(t, dtype=float)

    def voltage(self, t):
        return self.derivatives(t, 0)


def fourier_fit(waveform: AbstractWaveform, K: int = 16, n: int = 4096) -> Fourier:
    """Least-squares projection of one period of `waveform` onto K harmonics.

    `waveform` must have a ``period``; it is sampled at `n` uniform times of its first
    period (the L2 projection onto the Fourier basis is the discrete Fourier transform).
    """
    if K < 1 or n < 2 * K + 2:
        raise WaveformError(f"fourier_fit needs K >= 1 and n >= 2K + 2, got K={K}, n={n}")
    T = float(waveform.period)
    t = np.arange(n) * T / n
    V = np.asarray(waveform.voltage(t))
    c = np.fft.rfft(V) / n
    a0 = c[0].real
    a = 2.0 * c[1 : K + 1].real
    b = -2.0 * c[1 : K + 1].imag
    return Fourier(a0, a, b, T)


__all__ = ["Fourier", "fourier_fit"]
