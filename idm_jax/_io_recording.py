"""The :class:`Recording` class (one recording of a rig) and its analytic drive
(:func:`drive_to_waveform`); see :mod:`idm_jax.io`."""

from __future__ import annotations

import dataclasses

import numpy as np

from ._io_base import DRIVE_SOURCES, SENSOR_OFFSETS, V_LIMIT, DataError
from ._split import window_mask

#: The correlation of V with itself shifted by a lag above which the lag is a period
#: of the drive (a record holding two periods or more: ~1).
REPEAT_CORRELATION = 0.5


@dataclasses.dataclass
class Recording:
    """One recording: time [s], commanded voltage [V], measured displacement [m]."""

    t: np.ndarray
    V: np.ndarray
    x: np.ndarray
    name: str = "recording.csv"
    experiment: str = "stepping"
    drive: dict | None = None
    comments: list[str] = dataclasses.field(default_factory=list)
    extra: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    #: what :meth:`waveform`'s ``"auto"`` means for this recording: ``"auto"`` (the
    #: analytic drive if there is one, else the V column linearly interpolated) or a
    #: source the data chose (:func:`idm_jax.identify`'s ``drive``, set by the diagnosis)
    drive_source: str = "auto"
    #: the sensor's zero as a fit treats it (:data:`SENSOR_OFFSETS`): ``"none"`` (the
    #: model's zero is the sensor's), ``"constant"`` (an unknown offset c0) or
    #: ``"drift"`` (c0 + c1 t): nuisance parameters solved in closed form in every fit
    #: (projected out of the residual), never reported as physics
    sensor_offset: str = "none"
    #: ``"fit"`` (fitted in its fit window) or ``"validate"`` (never fitted, only
    #: predicted): case.json's ``role``
    role: str = "fit"
    #: (t0, t1) [s] on the recording's time axis: the samples a fit weighs (None: all)
    fit_window: tuple[float, float] | None = None
    #: (t0, t1) [s]: the samples a held-out error is measured on (None: none, or the
    #: whole record for ``role="validate"``)
    validate_window: tuple[float, float] | None = None
    #: constants of this run (model symbols) that replace the case's for this recording
    parameters: dict[str, float] = dataclasses.field(default_factory=dict)
    #: the fixed-body rig's form in a simulation: ``"auto"`` (:func:`idm_jax.rig_form`
    #: decides from the drive's bandwidth and the PE's resonance), ``"dynamic"``
    #: (eq. 6) or ``"quasi_static"`` (:class:`idm_jax.QuasiStatic`)
    rig: str = "auto"
    #: the amplifier's range [V] (case.json's ``limits.V_max``; default the paper's rig):
    #: the bound the drive built from the `V` column is checked against
    v_limit: float = V_LIMIT

    def __post_init__(self):
        if self.sensor_offset not in SENSOR_OFFSETS:
            raise DataError(
                f"{self.name}: sensor_offset {self.sensor_offset!r} is unknown: use one of "
                f"{SENSOR_OFFSETS}"
            )

    def fit_weights(self) -> np.ndarray:
        """Per-sample weights of a fit: 1 in the fit window (everywhere without one), 0
        elsewhere and everywhere for ``role="validate"``."""
        if self.role == "validate":
            return np.zeros(len(self))
        if self.fit_window is None:
            return np.ones(len(self))
        return window_mask(self.t, self.fit_window).astype(float)

    def validate_mask(self) -> np.ndarray:
        """The samples a held-out error is measured on (see :attr:`validate_window`)."""
        if self.validate_window is not None:
            return window_mask(self.t, self.validate_window)
        return np.full(len(self), self.role == "validate")

    def __len__(self) -> int:
        return int(self.t.size)

    @property
    def F(self) -> np.ndarray:
        """A spring-slider's measured spring force [N] (its column ``F``)."""
        if "F" not in self.extra:
            raise DataError(f"{self.name}: a {self.experiment} recording has no force column F")
        return self.extra["F"]

    @property
    def dt(self) -> float:
        return float(np.median(np.diff(self.t)))

    def waveform(self, source: str = "auto"):
        """The drive as an idm_jax waveform.

        `source`: ``"drive"`` the analytic `drive` object; ``"held"`` the `V` column as a
        DA converter holds it (zero-order hold, :func:`idm_jax.waveforms.held`);
        ``"linear"`` the `V` column linearly interpolated (a smoothing reconstruction
        filter); ``"auto"`` the recording's `drive_source`, which by default is the
        analytic drive if the recording has one, else linear.
        """
        from . import waveforms

        if source not in DRIVE_SOURCES:
            raise DataError(f"drive source {source!r} is unknown: use one of {DRIVE_SOURCES}")
        if source == "auto" and self.drive_source != "auto":
            return self.waveform(self.drive_source)
        if source == "drive" and not self.drive:
            raise DataError(
                f"{self.name}: no 'drive' object to simulate from; use the V "
                f"column (source 'held' or 'linear')"
            )
        if self.drive and source in ("drive", "auto"):
            return drive_to_waveform(self.drive)
        if source == "held":
            return waveforms.held(self.t, self.V, v_limit=self.v_limit)
        return waveforms.sampled(self.t, self.V, v_limit=self.v_limit)

    def period(self) -> float:
        """The drive's period T [s]: the `drive` object's (3 ms, Table 1, if it gives
        none), else the lag of the largest maximum of V's autocorrelation past 0.2 ms
        and past its first negative lobe, where the drive repeats (correlation at least
        :data:`REPEAT_CORRELATION`); a record of less than two periods: 1 / the
        frequency of the sinusoid that explains most of V."""
        if self.drive:
            return float(self.drive.get("T", 3e-3))
        V = self.V - np.mean(self.V)
        n = V.size
        ac = np.correlate(V, V, mode="full")[n - 1 :]
        lo = max(int(2e-4 / self.dt), 2)
        if n // 2 + 1 <= lo:
            return float(self.t[-1] - self.t[0])
        # past the first negative lobe: an oversampled slow drive's autocorrelation
        # falls from its first lags, which would otherwise be the maximum
        neg = np.flatnonzero(ac[lo : n // 2 + 1] < 0)
        lo = lo + int(neg[0]) if neg.size else lo
        power = float(np.mean(V**2))
        if power == 0:
            return float(self.t[-1] - self.t[0])
        hi = n // 2 + 1
        k = lo + int(np.argmax(ac[lo:hi]))
        # a peak inside the searched lags (not its edge) where V repeats itself
        if k < hi - 1 and ac[k] / ((n - k) * power) >= REPEAT_CORRELATION:
            return float(k * self.dt)
        # the drive does not repeat within the record (under two periods of it): the
        # frequency of the sinusoid (+ constant) that explains most of V, searched
        # around the strongest line of its zero-padded spectrum
        m = 8 * n
        f0 = (1 + int(np.argmax(np.abs(np.fft.rfft(V, m))[1:]))) / (m * self.dt)
        tt = self.t - self.t[0]

        def explained(f):
            A = np.stack([np.sin(2 * np.pi * f * tt), np.cos(2 * np.pi * f * tt), np.ones(n)], 1)
            c = np.linalg.lstsq(A, V, rcond=None)[0]
            return float(np.sum((A @ c) ** 2))

        fs = np.linspace(0.6 * f0, 1.4 * f0, 321)
        return float(1.0 / fs[int(np.argmax([explained(f) for f in fs]))])

    def cycles(self, source: str = "auto") -> int:
        """Number of periods of the analytic drive (1 for a drive from the V column)."""
        if self.drive and source in ("auto", "drive"):
            if "cycles" in self.drive:
                return int(self.drive["cycles"])
            T = float(self.drive.get("T", 3e-3))
            return max(1, int(round((self.t[-1] - self.t[0]) / T)))
        return 1


def drive_to_waveform(drive: dict):
    """A ``drive`` object (docs/data-formats.md) -> :class:`idm_jax.waveforms.Superellipse`."""
    from . import waveforms

    shape = drive.get("shape", "ellipse")
    p = {"ellipse": 2.0, "triangle": 1.0}.get(shape)
    if shape == "superellipse":
        p = float(drive.get("p", 2.0))
    if p is None:
        raise DataError(
            f"drive shape {shape!r} is unknown: use 'ellipse', 'triangle' or 'superellipse'"
        )
    return waveforms.superellipse(
        p=p,
        direction=drive.get("direction", "forward"),
        V_max=float(drive.get("V_max", 100.0)),
        T=float(drive.get("T", 3e-3)),
        t_r=float(drive.get("t_r", 5e-4)),
    )
