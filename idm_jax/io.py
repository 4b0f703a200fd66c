"""Recordings and cases in the format of docs/data-formats.md: read, validate, write.

A recording is a CSV with columns ``t`` [s], ``V`` [V], ``x`` [m] (extra columns are
kept in :attr:`Recording.extra`); ``#`` lines before the header are comments. A case is
a folder with ``case.json`` naming its recordings. Every reader checks its input and
raises :class:`DataError` with the file, the row and the fix. Writers never overwrite
an existing file unless told to (``overwrite=True``), and never an input file.

Bad input and what it raises (each message names the file, the row where there is one,
and the fix):

- file missing / empty / header only / one sample: `DataError` "no such file" /
  "the file is empty" / "holds no data" / "at least two samples";
- a required column missing, or a header typo (`T`, `volt`, ...): `DataError`
  "missing column(s) ..." with the closest header names ("did you mean");
- a column named twice: `DataError` "column ... appears twice";
- a row with too few/many values, a non-number: `DataError` "expected N values" /
  "is not a number";
- `t` not strictly increasing: `DataError` "t is not strictly increasing";
- NaN or inf in `t`, `V` or `x`: `DataError` "holds NaN or inf";
- `x` above 1 mm (micrometres written as metres): `DataError` "looks like micrometres";
- `V` below 0.25 V peak (kilovolts written as volts): `DataError` "looks like kilovolts";
- `V` beyond the amplifier's +-200 V: `DataError` "beyond the amplifier's +-200 V";
- `x` outside the sensor's +-25 um: :class:`SensorRangeWarning` naming the rows;
- a file that is not UTF-8 text, or holds NUL bytes: `DataError` "not a UTF-8 text
  file" / "is not CSV text";
- `case.json` missing, malformed, not an object, no recordings: `DataError`;
- a recording file that does not exist / lies outside the case folder: `DataError`
  "does not exist" / "outside the case folder; refusing";
- an unknown `experiment`, an unknown parameter, a bad `drive` object: `DataError`;
- a parameter or a limit that is not a finite number, an unknown key in `limits`:
  `DataError`;
- a `fit_split` that is not ``{"fit": [t0, t1], "validate": [t1, t2]}`` with increasing
  times, a window that holds fewer than 10 samples of its recording, an unknown
  `role` or `rig`, every recording ``role: validate``: `DataError` naming the fix;
- writing onto an existing file or an input file: `DataError` "refusing to
  overwrite" / "refusing to write over an input file".

Any input either loads or raises :class:`DataError` (never another exception), and
reading never writes anything.

**Limits of another rig.** The checks of the amplifier's +-200 V and the sensor's
+-25 um are those of the paper's rig. A case of a different rig states its own in
``case.json``, and :func:`read_case` checks its recordings against them::

    {"recordings": [...], "limits": {"V_max": 300.0, "x_max": 5e-5}}

``V_max`` [V] is the largest |V| the amplifier gives (beyond it: `DataError`),
``x_max`` [m] the sensor's range (beyond it: :class:`SensorRangeWarning`; the
"micrometres written as metres" check then starts at ``max(1 mm, x_max)``). Either
key may be left out (the paper's value is used). :func:`read_recording` takes the
same limits as ``v_limit=`` and ``sensor_range=``.
"""

from __future__ import annotations

# The readers and writers live in private modules, one concern each; this module is the
# public face and re-exports them.
from ._io_base import (
    DRIVE_SOURCES as DRIVE_SOURCES,
    EXPERIMENTS as EXPERIMENTS,
    LIMIT_KEYS as LIMIT_KEYS,
    REQUIRED as REQUIRED,
    RIG_FORMS as RIG_FORMS,
    SENSOR_OFFSETS as SENSOR_OFFSETS,
    SENSOR_RANGE as SENSOR_RANGE,
    V_LIMIT as V_LIMIT,
    DataError as DataError,
    SensorRangeWarning as SensorRangeWarning,
)
from ._io_case import Case as Case, read_case as read_case, write_case as write_case
from ._io_checks import validate_recording as validate_recording
from ._io_csv import read_recording as read_recording, write_recording as write_recording
from ._io_recording import Recording as Recording, drive_to_waveform as drive_to_waveform

# the fit-split helpers, importable from io too (idm_jax._split holds them)
from ._split import (
    ROLES as ROLES,
    check_window as check_window,
    parse_split as parse_split,
    window_mask as window_mask,
)

__all__ = [
    "Case",
    "DRIVE_SOURCES",
    "DataError",
    "EXPERIMENTS",
    "LIMIT_KEYS",
    "REQUIRED",
    "RIG_FORMS",
    "Recording",
    "SENSOR_OFFSETS",
    "SENSOR_RANGE",
    "SensorRangeWarning",
    "V_LIMIT",
    "drive_to_waveform",
    "read_case",
    "read_recording",
    "validate_recording",
    "write_case",
    "write_recording",
]
