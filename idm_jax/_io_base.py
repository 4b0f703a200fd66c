"""The data format's vocabulary and errors (see :mod:`idm_jax.io`).

The columns a recording needs, its experiments and drive sources, the paper's rig
limits, and :class:`DataError` / :class:`SensorRangeWarning`, which every reader and
writer of :mod:`idm_jax.io` raises. Imports nothing heavy.
"""

from __future__ import annotations

from ._errors import IDMError

SENSOR_RANGE = 25e-6  # +-25 um capacitive gap sensor (Section 4)
V_LIMIT = 200.0  # amplifier output range +-200 V
EXPERIMENTS = ("stepping", "fixed_body", "spring_slider")
#: How a recording's command reaches the PE (:meth:`Recording.waveform`).
DRIVE_SOURCES = ("auto", "drive", "held", "linear")
#: What a fit may add to the model's sensor reading (:attr:`Recording.sensor_offset`):
#: nothing, an unknown constant zero, or an unknown zero that drifts linearly in time.
SENSOR_OFFSETS = ("none", "constant", "drift")
REQUIRED = ("t", "V", "x")
#: The columns of each experiment's recordings: a spring–slider records the spring's
#: force F [N] (no drive voltage, no displacement)
COLUMNS = {"stepping": REQUIRED, "fixed_body": REQUIRED, "spring_slider": ("t", "F")}
#: The constants a spring–slider case gives: for the case, the slider's mass [kg] and
#: normal load [N] (default: its weight on a level track); for each recording, the
#: spring's stiffness [N/m] and the velocity of its driven end [m/s]
SLIDER_CASE = ("m_slider", "N")
SLIDER_RUN = ("k_spring", "v_drive")
G = 9.81  # m/s^2
RIG_FORMS = ("auto", "dynamic", "quasi_static")
LIMIT_KEYS = ("V_max", "x_max")  # case.json "limits": the amplifier's |V|, the sensor's |x|


class DataError(IDMError, ValueError):
    """A recording or case is malformed; the message names the file, the row and the fix."""


class SensorRangeWarning(IDMError, UserWarning):
    """A recording leaves the sensor's range (+-25 um unless the case says otherwise)."""


def _fail(path, msg, row=None) -> DataError:
    where = f"{path}" + (f", row {row}" if row is not None else "")
    return DataError(f"{where}: {msg}")
