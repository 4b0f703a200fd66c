"""The content checks of a recording: time axis, experiment, units, the rig's
amplifier and sensor limits (:func:`validate_recording`; see :mod:`idm_jax.io`)."""

from __future__ import annotations

import warnings

import numpy as np

from ._io_base import EXPERIMENTS, SENSOR_RANGE, V_LIMIT, SensorRangeWarning, _fail
from ._io_recording import Recording


def validate_recording(
    rec: Recording,
    path=None,
    header_row: int = 1,
    check_units=True,
    v_limit: float = V_LIMIT,
    sensor_range: float = SENSOR_RANGE,
):
    """Check a recording's content; raise :class:`DataError` or warn with the fix."""
    path = path or rec.name
    if rec.t.size < 2:
        raise _fail(path, "a recording needs at least two samples")
    d = np.diff(rec.t)
    if np.any(d <= 0):
        j = int(np.argmax(d <= 0))
        raise _fail(
            path,
            f"t is not strictly increasing (t = {rec.t[j + 1]!r} after {rec.t[j]!r}); sort "
            f"the samples and drop duplicates",
            header_row + 2 + j,
        )
    if rec.experiment not in EXPERIMENTS:
        raise _fail(path, f"unknown experiment {rec.experiment!r}: use one of {EXPERIMENTS}")
    if rec.experiment == "spring_slider":
        return  # a force record: no drive, no displacement sensor to check
    if check_units:
        xmax = float(np.max(np.abs(rec.x)))
        if xmax > max(1e-3, sensor_range):
            raise _fail(
                path,
                f"x reaches {xmax:.4g}, which looks like micrometres (or another unit) "
                f"written as metres: x must be in metres (divide micrometres by 1e6)",
            )
        vmax = float(np.max(np.abs(rec.V)))
        if vmax <= 0.25 and vmax > 0 and float(np.ptp(rec.V)) > 0:
            raise _fail(
                path,
                f"V spans only {vmax:.4g}: it looks like kilovolts; V must be in volts",
            )
        if vmax > v_limit:
            j = int(np.argmax(np.abs(rec.V) > v_limit))
            raise _fail(
                path,
                f"V reaches {vmax:.4g} V, beyond the amplifier's +-{v_limit:g} V "
                f"(is V in volts? another rig: give its limits in case.json, "
                f'"limits": {{"V_max": ...}})',
                header_row + 1 + j,
            )
    out = np.abs(rec.x) > sensor_range
    if out.any():
        idx = np.flatnonzero(out)
        warnings.warn(
            f"{path}: {idx.size} sample(s) of x leave the sensor's +-{sensor_range * 1e6:g} "
            f"um range "
            f"(rows {header_row + 1 + idx[0]}..{header_row + 1 + idx[-1]}); a real sensor "
            f"would clip them",
            SensorRangeWarning,
            stacklevel=3,
        )
