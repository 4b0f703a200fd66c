"""The drive waveforms' common ground: the amplifier's range, the waveform error, the
:class:`Drive` a waveform returns at a phase time and :class:`AbstractWaveform`, the
interface every drive implements (phase time: see :mod:`idm_jax.waveforms`)."""

from __future__ import annotations

import abc
from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._params import ParameterError

V_AMPLIFIER = 200.0  # the amplifier's output range is +-200 V (Section 4)


class WaveformError(ParameterError):
    """A waveform parameter is outside its allowed range."""


class Drive(NamedTuple):
    """The drive at a phase time tau: physical time, dt/dtau, voltage, dV/dtau."""

    t: Float[Array, ""]
    dt: Float[Array, ""]
    V: Float[Array, ""]
    dV: Float[Array, ""]


class AbstractWaveform(eqx.Module):
    """A drive voltage as a function of phase time (see :mod:`idm_jax.waveforms`)."""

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
