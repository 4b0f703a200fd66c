"""Recover the analytic drive of a recording that has no ``drive`` object.

The case format (docs/data-formats.md) makes the ``drive`` object optional. Without it
the `V` column (a 12-bit, sampled command) is the drive, and replaying its staircase
through the model is not what drove the PE (a superellipse): at 25-100 kHz that alone
leaves a residual of several nanometres and would pass for missing physics.
:func:`infer_drive` fits the superellipse family (direction, V_max, T, t_r, p) to the
`V` column and accepts it only if it reproduces every sample to within the DA
converter's resolution; otherwise the `V` column stays the drive.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

LSB = 400.0 / 4096  # 12-bit over +-200 V


def superellipse_voltage(t, V_max, T, t_r, p, direction="forward"):
    """The superellipse drive (docs/model.md) at physical times t (NumPy, for fitting)."""
    t = np.asarray(t, dtype=float)
    if direction == "backward":
        return V_max - superellipse_voltage(t + t_r, V_max, T, t_r, p, "forward")
    phi = np.mod(t, T)
    s = np.clip((phi - t_r) / (T - t_r), 0.0, 1.0)
    fall = V_max * np.maximum(1.0 - s**p, 0.0) ** (1.0 / p)
    return np.where(phi < t_r, V_max * phi / t_r, fall)


def _voltage(theta, direction, t):
    V_max, T, t_r, p = theta
    if not (T > 0 and 0 < t_r < T and p > 0 and abs(V_max) <= 200):
        return np.full_like(t, 1e3)
    return superellipse_voltage(t, V_max, T, t_r, p, direction)


def infer_drive(rec, tol: float = 0.75 * LSB) -> dict | None:
    """A ``drive`` dict (docs/data-formats.md) that reproduces `rec.V`, or None."""
    if rec.drive:
        return rec.drive
    t = np.asarray(rec.t - rec.t[0], dtype=float)
    V = np.asarray(rec.V, dtype=float)
    if t.size < 20 or V.min() < -2 * LSB or V.max() <= 10 * LSB:
        return None
    V_max = float(V.max())
    dV = np.diff(V) / np.diff(t)
    fast = np.abs(dV) > 0.5 * np.abs(dV).max()
    rate = float(np.median(np.abs(dV[fast])))
    t_r0 = V_max / rate
    # period: spacing of the starts of the fast segments
    starts = np.flatnonzero(np.diff(fast.astype(int)) == 1) + 1
    T0 = float(np.median(np.diff(t[starts]))) if starts.size >= 2 else 3e-3
    best = None
    for direction in ("forward", "backward"):
        for p0 in (1.0, 2.0):
            th0 = np.array([V_max, T0, t_r0, p0])
            try:
                sol = least_squares(
                    lambda th: _voltage(th, direction, t) - V,
                    th0,
                    x_scale=np.array([10.0, 1e-4, 1e-5, 0.1]),
                    max_nfev=60,
                )
            except Exception:
                continue
            err = float(np.max(np.abs(sol.fun)))
            if best is None or err < best[0]:
                best = (err, direction, sol.x)
    if best is None or best[0] > tol:
        return None
    err, direction, (V_max, T, t_r, p) = best
    if abs(p - 1.0) < 1e-3 and t_r > T / 2:  # a triangle read backwards: same voltage
        direction = "forward" if direction == "backward" else "backward"
        t_r = T - t_r
    # snap to round values when they reproduce the samples as well (a lab's settings)
    snapped = np.array([round(V_max, 2), round(T, 7), round(t_r, 7), round(p, 3)])
    if np.max(np.abs(_voltage(snapped, direction, t) - V)) <= tol:
        V_max, T, t_r, p = snapped
    cycles = max(int(round(t[-1] / T)), 1)
    shape = "ellipse" if abs(p - 2) < 1e-3 else "triangle" if abs(p - 1) < 1e-3 else "superellipse"
    d = {
        "shape": shape,
        "direction": direction,
        "V_max": float(V_max),
        "T": float(T),
        "t_r": float(t_r),
        "cycles": cycles,
    }
    if shape == "superellipse":
        d["p"] = float(p)
    if shape == "ellipse":
        d["p"] = 2.0
    return d
