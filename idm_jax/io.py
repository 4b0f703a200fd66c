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

import csv
import dataclasses
import difflib
import json
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ._errors import IDMError
from ._split import ROLES, check_window, parse_split, window_mask

SENSOR_RANGE = 25e-6  # +-25 um capacitive gap sensor (Section 4)
V_LIMIT = 200.0  # amplifier output range +-200 V
EXPERIMENTS = ("stepping", "fixed_body")
#: How a recording's command reaches the PE (:meth:`Recording.waveform`).
DRIVE_SOURCES = ("auto", "drive", "held", "linear")
#: What a fit may add to the model's sensor reading (:attr:`Recording.sensor_offset`):
#: nothing, an unknown constant zero, or an unknown zero that drifts linearly in time.
SENSOR_OFFSETS = ("none", "constant", "drift")
REQUIRED = ("t", "V", "x")
RIG_FORMS = ("auto", "dynamic", "quasi_static")
LIMIT_KEYS = ("V_max", "x_max")  # case.json "limits": the amplifier's |V|, the sensor's |x|


class DataError(IDMError, ValueError):
    """A recording or case is malformed; the message names the file, the row and the fix."""


class SensorRangeWarning(IDMError, UserWarning):
    """A recording leaves the sensor's range (+-25 um unless the case says otherwise)."""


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
            return waveforms.held(self.t, self.V)
        return waveforms.sampled(self.t, self.V)

    def period(self) -> float:
        """The drive's period T [s]: the `drive` object's (3 ms, Table 1, if it gives
        none), else the lag of the largest maximum of V's autocorrelation past 0.2 ms
        and past its first negative lobe."""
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
        return float((lo + int(np.argmax(ac[lo : n // 2 + 1]))) * self.dt)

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


@dataclasses.dataclass
class Case:
    """A folder of recordings of one device (docs/data-formats.md), with the parameters
    the user knows."""

    path: Path
    description: str
    parameters: dict[str, float]
    recordings: list[Recording]
    #: the rig's limits from case.json ("V_max", "x_max"); empty: the paper's rig
    limits: dict[str, float] = dataclasses.field(default_factory=dict)

    def by_experiment(self, experiment: str) -> list[Recording]:
        return [r for r in self.recordings if r.experiment == experiment]


def _fail(path, msg, row=None) -> DataError:
    where = f"{path}" + (f", row {row}" if row is not None else "")
    return DataError(f"{where}: {msg}")


def _read_text(path: Path) -> str:
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            return fh.read()
    except UnicodeDecodeError as exc:
        raise DataError(
            f"{path}: not a UTF-8 text file (byte {exc.start}): save it as UTF-8 CSV text"
        ) from None
    except OSError as exc:
        raise DataError(f"{path}: cannot be read ({exc.strerror or exc})") from None


def _csv_row(path, line: str, row: int) -> list[str]:
    try:
        return next(csv.reader([line]))
    except (csv.Error, StopIteration) as exc:
        raise _fail(path, f"is not CSV text ({exc or 'an empty row'})", row) from None


def read_recording(
    path,
    experiment: str = "stepping",
    drive: dict | None = None,
    check_units: bool = True,
    v_limit: float = V_LIMIT,
    sensor_range: float = SENSOR_RANGE,
) -> Recording:
    """Read and validate one recording CSV (see the module docstring).

    `v_limit` [V] and `sensor_range` [m] are the rig's limits (default: the paper's
    +-200 V amplifier and +-25 um sensor); ``check_units=False`` skips the unit and
    amplifier checks altogether.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    comments: list[str] = []
    lines = _read_text(path).splitlines()
    i = 0
    while i < len(lines) and (lines[i].startswith("#") or not lines[i].strip()):
        if lines[i].startswith("#"):
            comments.append(lines[i][1:].strip())
        i += 1
    if i >= len(lines):
        raise _fail(path, "the file is empty (no header row): it needs a header t,V,x and samples")
    header_row = i + 1
    header = [h.strip() for h in _csv_row(path, lines[i], header_row)]
    dups = sorted({h for h in header if header.count(h) > 1})
    if dups:
        raise _fail(
            path,
            f"column(s) {', '.join(dups)} appear twice in the header "
            f"{header}; rename or drop the duplicate",
            header_row,
        )
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        hint = ""
        lower = {h.lower(): h for h in header}
        others = [h for h in header if h not in REQUIRED]
        for m in missing:
            if m.lower() in lower:
                hint += f" (found {lower[m.lower()]!r}: column names are case-sensitive)"
            else:
                near = (
                    difflib.get_close_matches(m, others, n=1, cutoff=0.5)
                    or [h for h in others if h.lower().startswith(m.lower())][:1]
                )
                if near:
                    hint += f" (did you mean {near[0]!r} for {m!r}?)"
        raise _fail(
            path,
            f"missing column(s) {', '.join(missing)} in the header {header}; a recording "
            f"needs columns t [s], V [V], x [m]{hint}",
            header_row,
        )
    body = [ln for ln in lines[i + 1 :] if ln.strip()]
    if not body:
        raise _fail(path, "the header has no samples below it: the file holds no data")
    cols: dict[str, list[float]] = {h: [] for h in header}
    for k, ln in enumerate(body):
        row = header_row + 1 + k
        vals = _csv_row(path, ln, row)
        if len(vals) != len(header):
            raise _fail(path, f"expected {len(header)} values, found {len(vals)}", row)
        for h, v in zip(header, vals):
            try:
                cols[h].append(float(v))
            except ValueError:
                if h in REQUIRED:
                    raise _fail(path, f"column {h}: {v!r} is not a number", row) from None
                cols[h].append(math.nan)
    arrays = {h: np.asarray(v, dtype=float) for h, v in cols.items()}
    for h in REQUIRED:
        bad = ~np.isfinite(arrays[h])
        if bad.any():
            j = int(np.argmax(bad))
            raise _fail(
                path,
                f"column {h} holds NaN or inf ({int(bad.sum())} sample(s)); remove or "
                f"interpolate those rows",
                header_row + 1 + j,
            )
    rec = Recording(
        t=arrays["t"],
        V=arrays["V"],
        x=arrays["x"],
        name=path.name,
        experiment=experiment,
        drive=drive,
        comments=comments,
        extra={h: a for h, a in arrays.items() if h not in REQUIRED},
    )
    validate_recording(
        rec,
        path=path,
        header_row=header_row,
        check_units=check_units,
        v_limit=v_limit,
        sensor_range=sensor_range,
    )
    return rec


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


def write_recording(path, rec: Recording, overwrite: bool = False, protect=()) -> Path:
    """Write a recording CSV (columns t,V,x plus extras); refuses to overwrite."""
    path = Path(path)
    _check_writable(path, overwrite, protect)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = ["t", "V", "x"] + list(rec.extra)
    cols = [rec.t, rec.V, rec.x] + [rec.extra[k] for k in rec.extra]
    with open(path, "w", newline="") as fh:
        for c in rec.comments:
            fh.write(f"# {c}\n")
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*cols):
            w.writerow([repr(float(v)) for v in row])
    return path


def _check_writable(path: Path, overwrite: bool, protect=()):
    rp = path.resolve()
    for q in protect:
        if Path(q).resolve() == rp:
            raise DataError(f"{path}: refusing to write over an input file; choose another path")
    if path.exists() and not overwrite:
        raise DataError(
            f"{path} exists: refusing to overwrite it; choose another path or delete it first"
        )


def _number(x) -> bool:
    """A finite JSON number (not a bool)."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return False
    try:
        return math.isfinite(float(x))
    except OverflowError:  # an integer beyond float
        return False


def _read_limits(cj: Path, meta: dict) -> dict[str, float]:
    limits = meta.get("limits", {})
    if limits is None:
        return {}
    if not isinstance(limits, dict):
        raise DataError(
            f'{cj}: \'limits\' must be an object such as {{"V_max": 300.0, "x_max": 5e-5}}'
        )
    unknown = sorted(str(k) for k in limits if k not in LIMIT_KEYS)
    if unknown:
        raise DataError(f"{cj}: unknown limit(s) {unknown}; use V_max [V] and x_max [m]")
    for k, v in limits.items():
        if not _number(v) or not float(v) > 0:
            raise DataError(f"{cj}: limits.{k} must be a positive number, got {v!r}")
    return {k: float(v) for k, v in limits.items()}


def _read_entry_extras(cj: Path, j: int, item: dict, rec: Recording, case_split: dict):
    """A recording entry's ``role``, ``fit_split``, ``parameters`` and ``rig``."""
    from ._params import PARAMETER_TABLE

    where = f"{cj}: recordings[{j}]"
    role = item.get("role", "fit")
    if role not in ROLES:
        raise DataError(f"{where}.role is {role!r}; use 'fit' or 'validate'")
    rig = item.get("rig", "auto")
    if rig not in RIG_FORMS:
        raise DataError(f"{where}.rig is {rig!r}; use one of {', '.join(map(repr, RIG_FORMS))}")
    own = parse_split(f"{where}", item.get("fit_split"), DataError)
    # a validation-only record is predicted whole unless its own entry says otherwise
    split = own if (own or role == "validate") else case_split
    params = item.get("parameters", {}) or {}
    if not isinstance(params, dict):
        raise DataError(f"{where}.parameters must be an object of symbol: value")
    unknown = [k for k in params if k not in PARAMETER_TABLE]
    if unknown:
        raise DataError(f"{where}.parameters: unknown symbol(s) {unknown}; use the model's")
    bad = [k for k, v in params.items() if not _number(v)]
    if bad:
        raise DataError(f"{where}.parameters: {bad} must be finite numbers")
    rec.role, rec.rig = role, rig
    rec.parameters = {k: float(v) for k, v in params.items()}
    if role == "fit" and "fit" in split:
        check_window(f"{where} ({rec.name})", rec.t, "fit", split["fit"], DataError)
        rec.fit_window = split["fit"]
    if "validate" in split:
        check_window(f"{where} ({rec.name})", rec.t, "validate", split["validate"], DataError)
        rec.validate_window = split["validate"]


def read_case(path) -> Case:
    """Read and validate a case folder (``case.json`` plus its recordings).

    Any input either loads or raises :class:`DataError`; ``case.json``'s optional
    ``limits`` (``V_max`` [V], ``x_max`` [m]) replace the paper's rig limits in the
    checks of every recording (see the module docstring).
    """
    path = Path(path)
    cj = path / "case.json"
    if not path.is_dir():
        raise DataError(f"{path}: not a folder; a case is a folder holding case.json")
    if not cj.is_file():
        raise DataError(f"{path}: no case.json in the folder (see the data format documentation)")
    try:
        meta = json.loads(_read_text(cj))
    except json.JSONDecodeError as exc:
        raise DataError(
            f"{cj}: malformed JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}"
        ) from None
    except RecursionError:
        raise DataError(f"{cj}: nested too deeply to be a case.json") from None
    if not isinstance(meta, dict):
        raise DataError(f"{cj}: the top level must be an object with 'recordings'")
    recs = meta.get("recordings")
    if not isinstance(recs, list) or not recs:
        raise DataError(f"{cj}: 'recordings' must be a non-empty list of {{file, experiment}}")
    params = meta.get("parameters", {}) or {}
    if not isinstance(params, dict):
        raise DataError(f"{cj}: 'parameters' must be an object of symbol: value")
    from ._params import PARAMETER_TABLE

    unknown = [k for k in params if k not in PARAMETER_TABLE]
    if unknown:
        raise DataError(f"{cj}: unknown parameter(s) {unknown}; use the model's symbols")
    bad = [k for k, v in params.items() if not _number(v)]
    if bad:
        raise DataError(
            f"{cj}: parameter(s) {bad} must be finite numbers, got {[params[k] for k in bad]}"
        )
    limits = _read_limits(cj, meta)
    case_split = parse_split(str(cj), meta.get("fit_split"), DataError)
    v_limit, sensor_range = limits.get("V_max", V_LIMIT), limits.get("x_max", SENSOR_RANGE)
    root = path.resolve()
    out: list[Recording] = []
    for j, item in enumerate(recs):
        if not isinstance(item, dict) or "file" not in item:
            raise DataError(f"{cj}: recordings[{j}] needs a 'file'")
        name = item["file"]
        if not isinstance(name, str) or not name.strip():
            raise DataError(f"{cj}: recordings[{j}].file must be a file name, got {name!r}")
        try:
            f = (path / name).resolve()
            inside, exists = root in f.parents, f.is_file()
        except (OSError, ValueError) as exc:  # a NUL byte, a name too long, ...
            raise DataError(
                f"{cj}: recordings[{j}] names {name!r}, which cannot be a file ({exc})"
            ) from None
        if not inside:
            raise DataError(
                f"{cj}: recordings[{j}] names {name!r}, outside the case folder; "
                f"refusing to read it (copy the file into the case)"
            )
        if not exists:
            raise DataError(f"{cj}: recordings[{j}] names {name!r}, which does not exist")
        exp = item.get("experiment", "stepping")
        if not isinstance(exp, str) or exp not in EXPERIMENTS:
            raise DataError(
                f"{cj}: recordings[{j}] has unknown experiment {exp!r}; use 'stepping' or "
                f"'fixed_body'"
            )
        drive = item.get("drive")
        if drive is not None and not isinstance(drive, dict):
            raise DataError(f"{cj}: recordings[{j}].drive must be an object")
        if drive is not None:
            try:
                drive_to_waveform(drive)
            except (ValueError, TypeError, KeyError, ArithmeticError) as exc:
                raise DataError(f"{cj}: recordings[{j}].drive is invalid: {exc}") from None
        offset = item.get("sensor_offset", "none")
        if offset not in SENSOR_OFFSETS:
            raise DataError(
                f"{cj}: recordings[{j}].sensor_offset is {offset!r}; use one of "
                f"{', '.join(map(repr, SENSOR_OFFSETS))}"
            )
        names = [r.name for r in out]
        if name in names:
            raise DataError(f"{cj}: recordings[{j}] names {name!r} a second time")
        out.append(
            read_recording(
                f, experiment=exp, drive=drive, v_limit=v_limit, sensor_range=sensor_range
            )
        )
        out[-1].name = name
        out[-1].sensor_offset = offset
        _read_entry_extras(cj, j, item, out[-1], case_split)
    if all(r.role == "validate" for r in out):
        raise DataError(f'{cj}: every recording has role "validate": nothing is left to fit')
    return Case(
        path=path,
        description=str(meta.get("description", "")),
        parameters={k: float(v) for k, v in params.items()},
        recordings=out,
        limits=limits,
    )


def write_case(
    path,
    recordings: list[Recording],
    description: str = "",
    parameters: dict[str, float] | None = None,
    overwrite: bool = False,
    extra_meta: dict[str, Any] | None = None,
    limits: dict[str, float] | None = None,
) -> Path:
    """Write a case folder: the recordings as CSV files and ``case.json``.

    Every target is checked before anything is written (no half-written case);
    `limits` (``V_max``, ``x_max``) are written to ``case.json`` for a rig other than
    the paper's.
    """
    path = Path(path)
    cj = path / "case.json"
    for target in [path / rec.name for rec in recordings] + [cj]:
        _check_writable(target, overwrite)
    if limits:
        _read_limits(cj, {"limits": limits})
    path.mkdir(parents=True, exist_ok=True)
    items = []
    for rec in recordings:
        write_recording(path / rec.name, rec, overwrite=overwrite)
        item: dict[str, Any] = {"file": rec.name, "experiment": rec.experiment}
        if rec.drive:
            item["drive"] = rec.drive
        if rec.sensor_offset != "none":
            item["sensor_offset"] = rec.sensor_offset
        if rec.role != "fit":
            item["role"] = rec.role
        if rec.rig != "auto":
            item["rig"] = rec.rig
        if rec.parameters:
            item["parameters"] = dict(rec.parameters)
        split = {
            k: list(w)
            for k, w in (("fit", rec.fit_window), ("validate", rec.validate_window))
            if w is not None
        }
        if split:
            item["fit_split"] = split
        items.append(item)
    meta: dict[str, Any] = {
        "description": description,
        "parameters": parameters or {},
        "recordings": items,
    }
    if limits:
        meta["limits"] = dict(limits)
    if extra_meta:
        meta.update(extra_meta)
    cj.write_text(json.dumps(meta, indent=2) + "\n")
    return path
