"""Slip events of a spring–slider force record, and the segments a fit predicts.

A slip is a fast drop of the spring force: the force falls by more than a threshold
(10 times the sample noise, and at least 5 % of the force's span) within
:data:`DROP_WINDOW` seconds. Its start is the force's peak before the drop, its end the
minimum after it. The impulsive sensor noise of real records is removed first by a
running median over :data:`MEDIAN_SAMPLES` samples (shorter than any slip).

A fit predicts the record one slip at a time: each *segment* starts in the middle of a
stick phase, where the slider is at rest on its contact and its state follows from the
measured force (:func:`idm_jax._slider_model.at_rest`), and its contact age from the
time since the last slip ended; it runs through the next slip to the middle of the next
stick phase. A record without slips (steady sliding, or an oscillation without rest) is
one segment from its first sample, started in steady sliding at the drive velocity, its
first :data:`TRANSIENT` seconds not weighed.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.signal import medfilt

MEDIAN_SAMPLES = 9
DROP_WINDOW = 0.02  # s
TRANSIENT = 0.05  # s


def despike(F) -> np.ndarray:
    """`F` through a running median of :data:`MEDIAN_SAMPLES` samples."""
    F = np.asarray(F, dtype=float)
    if F.size < MEDIAN_SAMPLES:
        return F.copy()
    return medfilt(F, MEDIAN_SAMPLES)


def sample_noise(F) -> float:
    """The force's sample noise [N]: the spread of what the running median removes,
    its largest 1 % (the impulsive spikes) left out."""
    F = np.asarray(F, dtype=float)
    d = F - despike(F)
    keep = np.abs(d) <= np.quantile(np.abs(d), 0.99)
    return float(np.std(d[keep])) if keep.any() else 0.0


def slips(t, F) -> list[tuple[int, int]]:
    """``(peak, minimum)`` sample indices of every slip of the (despiked) force `F`."""
    t = np.asarray(t, dtype=float)
    F = np.asarray(F, dtype=float)
    if t.size < 4:
        return []
    dt = float(np.median(np.diff(t)))
    w = max(2, int(round(DROP_WINDOW / dt)))
    if F.size <= 2 * w:
        return []
    thr = max(10.0 * sample_noise(F), 0.05 * float(np.ptp(F)), 1e-12)
    drop = F[:-w] - F[w:]
    idx = np.flatnonzero(drop > thr)
    out: list[tuple[int, int]] = []
    i = 0
    while i < idx.size:
        k = i
        while k + 1 < idx.size and idx[k + 1] - idx[k] < w:
            k += 1
        a0 = max(int(idx[i]) - w, out[-1][1] + 1 if out else 0)
        b = min(int(idx[k]) + 2 * w, F.size - 1)
        if a0 < b:
            peak = a0 + int(np.argmax(F[a0 : int(idx[k]) + w]))
            low = peak + int(np.argmin(F[peak : b + 1]))
            if low > peak:
                out.append((peak, low))
        i = k + 1
    return out


#: samples of the windows in which :func:`stick_noise` fits a straight line
NOISE_WINDOW = 40


def stick_noise(t, Fd, ev) -> float:
    """The noise of the despiked force [N] as a fit sees it: the spread about straight
    lines fitted to windows of :data:`NOISE_WINDOW` samples outside the slips (where
    the loading force is a ramp), the median over the windows."""
    slip = phases(len(t), ev)
    n = NOISE_WINDOW
    out = []
    for a in range(0, len(t) - n, n):
        if slip[a : a + n].any():
            continue
        tt, ff = t[a : a + n] - t[a], Fd[a : a + n]
        A = np.stack([np.ones(n), tt], axis=1)
        coef, *_ = np.linalg.lstsq(A, ff, rcond=None)
        out.append(float(np.sqrt(np.sum((ff - A @ coef) ** 2) / (n - 2))))
    return float(np.median(out)) if out else sample_noise(Fd)


@dataclasses.dataclass(frozen=True)
class Segment:
    """Samples ``[start, stop)`` of a record predicted from one initial state."""

    start: int
    stop: int
    kind: str  # "stick" (starts at rest) or "steady" (starts sliding)
    age: float  # contact age at the start [s] (stick), 0 for steady
    weigh_from: int  # the first weighed sample


def segments(t, F) -> tuple[list[Segment], list[tuple[int, int]]]:
    """The segments of a record (module docstring) and its slips."""
    t = np.asarray(t, dtype=float)
    ev = slips(t, F)
    if len(ev) < 2:
        w0 = int(np.searchsorted(t, t[0] + TRANSIENT))
        return [Segment(0, t.size, "steady", 0.0, min(w0, t.size - 1))], ev
    mids = [(ev[j][1] + ev[j + 1][0]) // 2 for j in range(len(ev) - 1)]
    segs = []
    for j in range(len(mids)):
        stop = mids[j + 1] if j + 1 < len(mids) else t.size
        start = mids[j]
        if stop - start < 4:
            continue
        age = float(t[start] - t[ev[j][1]])
        segs.append(Segment(start, stop, "stick", age, start))
    return segs, ev


def phases(n: int, ev: list[tuple[int, int]]) -> np.ndarray:
    """Per sample: True in a slip (between a slip's peak and its minimum)."""
    out = np.zeros(n, dtype=bool)
    for a, b in ev:
        out[a : b + 1] = True
    return out
