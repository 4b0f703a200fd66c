"""Recording CSV files: :func:`read_recording` (parse, then check) and
:func:`write_recording`; see :mod:`idm_jax.io`."""

from __future__ import annotations

import csv
import difflib
import math
from pathlib import Path

import numpy as np

from ._io_base import COLUMNS, REQUIRED, SENSOR_RANGE, V_LIMIT, DataError, _fail
from ._io_checks import validate_recording
from ._io_files import _check_writable, _read_text
from ._io_recording import Recording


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
        raise _fail(path, "the file is empty (no header row): it needs a header row and samples")
    header_row = i + 1
    required = COLUMNS.get(experiment, REQUIRED)
    what = (
        "columns t [s], F [N] (a spring-slider's spring force)"
        if experiment == "spring_slider"
        else "columns t [s], V [V], x [m]"
    )
    header = [h.strip() for h in _csv_row(path, lines[i], header_row)]
    dups = sorted({h for h in header if header.count(h) > 1})
    if dups:
        raise _fail(
            path,
            f"column(s) {', '.join(dups)} appear twice in the header "
            f"{header}; rename or drop the duplicate",
            header_row,
        )
    missing = [c for c in required if c not in header]
    if missing:
        hint = ""
        lower = {h.lower(): h for h in header}
        others = [h for h in header if h not in required]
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
            f"needs {what}{hint}",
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
                if h in required:
                    raise _fail(path, f"column {h}: {v!r} is not a number", row) from None
                cols[h].append(math.nan)
    arrays = {h: np.asarray(v, dtype=float) for h, v in cols.items()}
    for h in required:
        bad = ~np.isfinite(arrays[h])
        if bad.any():
            j = int(np.argmax(bad))
            raise _fail(
                path,
                f"column {h} holds NaN or inf ({int(bad.sum())} sample(s)); remove or "
                f"interpolate those rows",
                header_row + 1 + j,
            )
    if experiment == "spring_slider":  # no drive voltage, no displacement: zeros
        zeros = np.zeros_like(arrays["t"])
        arrays = {"V": zeros, "x": zeros, **arrays}
    rec = Recording(
        t=arrays["t"],
        V=arrays["V"],
        x=arrays["x"],
        name=path.name,
        experiment=experiment,
        drive=drive,
        comments=comments,
        extra={h: a for h, a in arrays.items() if h not in REQUIRED},
        v_limit=float(v_limit),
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


def write_recording(path, rec: Recording, overwrite: bool = False, protect=()) -> Path:
    """Write a recording CSV (columns t,V,x plus extras; a spring-slider's t,F plus
    extras); refuses to overwrite."""
    path = Path(path)
    _check_writable(path, overwrite, protect)
    path.parent.mkdir(parents=True, exist_ok=True)
    if rec.experiment == "spring_slider":
        names = ["t"] + list(rec.extra)
        cols = [rec.t] + [rec.extra[k] for k in rec.extra]
    else:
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
