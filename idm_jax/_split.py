"""Fit and validation windows of a recording (case.json's ``fit_split`` and ``role``).

A case, or one recording's entry, may carry
``"fit_split": {"fit": [t0, t1], "validate": [t1, t2]}`` in seconds on the
recording's own time axis (its ``t`` column), and an entry may say
``"role": "validate"``: never fitted, only predicted. Every fit then weighs the fit
window's samples only; the model's states still run through the whole record, driven
by its ``V``. A recording with no split is fitted whole and validates nothing.
"""

from __future__ import annotations

import math

import numpy as np

from ._errors import IDMError

#: What a recording is for: fitted (in its fit window) or only predicted.
ROLES = ("fit", "validate")
WINDOW_KEYS = ("fit", "validate")
#: a window must hold at least this many samples of its recording
MIN_WINDOW_SAMPLES = 10


def parse_split(where: str, split, error=IDMError) -> dict[str, tuple[float, float]]:
    """``{"fit": (t0, t1), "validate": (t1, t2)}`` from a case.json ``fit_split``
    object (either key may be left out); `error` is raised with `where` and the fix."""
    if split is None:
        return {}
    if not isinstance(split, dict):
        raise error(
            f'{where}: fit_split must be an object such as {{"fit": [7.0, 9.0], '
            f'"validate": [9.0, 10.0]}} (seconds on the recording\'s time axis)'
        )
    unknown = sorted(str(k) for k in split if k not in WINDOW_KEYS)
    if unknown:
        raise error(f"{where}: fit_split has unknown key(s) {unknown}; use 'fit' and 'validate'")
    out = {}
    for k, w in split.items():
        ok = (
            isinstance(w, (list, tuple))
            and len(w) == 2
            and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                for v in w
            )
        )
        if not ok or not float(w[0]) < float(w[1]):
            raise error(
                f"{where}: fit_split.{k} must be two increasing times [t_start, t_end] in "
                f"seconds, got {w!r}"
            )
        out[k] = (float(w[0]), float(w[1]))
    return out


def window_mask(t: np.ndarray, window: tuple[float, float]) -> np.ndarray:
    """Samples with ``t0 <= t < t1`` (the last sample of the record included when
    ``t1`` is at or past it)."""
    t = np.asarray(t, float)
    m = (t >= window[0]) & (t < window[1])
    if window[0] <= t[-1] <= window[1]:
        m |= t == t[-1]
    return m


def check_window(name: str, t: np.ndarray, key: str, window, error=IDMError) -> None:
    """Refuse a window that holds fewer than :data:`MIN_WINDOW_SAMPLES` samples."""
    n = int(window_mask(t, window).sum())
    if n < MIN_WINDOW_SAMPLES:
        raise error(
            f"{name}: the {key} window [{window[0]:g}, {window[1]:g}] s holds {n} sample(s) "
            f"of a recording from t = {float(t[0]):g} to {float(t[-1]):g} s; fit_split "
            f"is in seconds on the recording's own time axis (its t column)"
        )
