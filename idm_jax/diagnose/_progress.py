"""The diagnosis's progress lines on stderr."""

from __future__ import annotations

import sys
import time


def _log(progress, msg, t0):
    if progress:
        sys.stderr.write(f"[diagnose {time.perf_counter() - t0:6.1f} s] {msg}\n")
        sys.stderr.flush()
