"""The diagnosis's progress lines on stderr, with an estimate of the time left."""

from __future__ import annotations

import sys
import time

import numpy as np

#: A refit's time as a share of the baseline identification's, the guess before any
#: refit of the diagnosis has been timed (measured on a 2-core CPU: 0.14-0.2 on the
#: 150 V actuator record, 0.4 on a 3-recording stepping case, 0.26 on a 5-recording one)
PRIOR_REFIT_SHARE = 0.3


def _log(progress, msg, t0):
    if progress:
        sys.stderr.write(f"[diagnose {time.perf_counter() - t0:6.1f} s] {msg}\n")
        sys.stderr.flush()


def time_left(n_refits: int, refit_times, baseline_s: float) -> str:
    """What the progress line says of `n_refits` refits still to run: their time at the
    median of the diagnosis's refits so far (`refit_times` [s]), or, before the first,
    at :data:`PRIOR_REFIT_SHARE` of the baseline's `baseline_s` [s]. Restarts (a refit
    that stops short of the noise is started again) are not counted."""
    if refit_times:
        per, how = float(np.median(refit_times)), "the median refit so far"
    else:
        per, how = PRIOR_REFIT_SHARE * baseline_s, "guessed from the baseline's time"
    n = max(int(n_refits), 0)
    return f"about {n * per:.0f} s left for {n} refit(s) ({per:.0f} s each, {how}; restarts extra)"
