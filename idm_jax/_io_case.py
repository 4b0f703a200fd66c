"""Case folders: ``case.json`` and its recordings (:class:`Case`, :func:`read_case`,
:func:`write_case`); see :mod:`idm_jax.io`."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

from ._io_base import (
    EXPERIMENTS,
    LIMIT_KEYS,
    RIG_FORMS,
    SENSOR_OFFSETS,
    SENSOR_RANGE,
    SLIDER_CASE,
    SLIDER_RUN,
    V_LIMIT,
    DataError,
)
from ._io_csv import read_recording, write_recording
from ._io_files import _check_writable, _read_text
from ._io_recording import Recording, drive_to_waveform
from ._split import ROLES, check_window, parse_split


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


def _symbols(slider: bool) -> set:
    """The constants a case.json may give: the IDM's symbols, or a spring-slider's."""
    from ._params import PARAMETER_TABLE

    return set(SLIDER_CASE + SLIDER_RUN) if slider else set(PARAMETER_TABLE)


def _read_entry_extras(cj: Path, j: int, item: dict, rec: Recording, case_split: dict):
    """A recording entry's ``role``, ``fit_split``, ``parameters`` and ``rig``."""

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
    allowed = _symbols(rec.experiment == "spring_slider")
    unknown = [k for k in params if k not in allowed]
    if unknown:
        raise DataError(
            f"{where}.parameters: unknown symbol(s) {unknown}; use one of {sorted(allowed)}"
        )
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


def _check_slider(cj, params: dict, recs: list[Recording]) -> None:
    """A spring-slider case names its slider's mass and every spring and drive velocity."""
    if "m_slider" not in params:
        raise DataError(f'{cj}: a spring_slider case needs "parameters": {{"m_slider": kg}}')
    for v_key in SLIDER_CASE + SLIDER_RUN:
        v = params.get(v_key)
        if v is not None and not float(v) > 0:
            raise DataError(f"{cj}: parameters.{v_key} must be positive, got {v!r}")
    for r in recs:
        for key in SLIDER_RUN:
            v = r.parameters.get(key, params.get(key))
            if v is None:
                raise DataError(
                    f'{cj}: recording {r.name} needs "parameters": {{"{key}": ...}} '
                    f"(k_spring in N/m, v_drive in m/s), in its entry or the case's"
                )
            if not v > 0:
                raise DataError(f"{cj}: recording {r.name}: {key} must be positive, got {v!r}")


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
    exps = {
        e
        for item in recs
        if isinstance(item, dict) and isinstance(e := item.get("experiment", "stepping"), str)
    }
    slider = "spring_slider" in exps
    if slider and len(exps) > 1:
        raise DataError(
            f"{cj}: a case holds either spring_slider recordings or IDM recordings "
            f"(stepping, fixed_body), not both: put them in two case folders"
        )
    allowed = _symbols(slider)
    unknown = [k for k in params if k not in allowed]
    if unknown:
        raise DataError(
            f"{cj}: unknown parameter(s) {unknown}; use "
            + ("one of " + str(sorted(allowed)) if slider else "the model's symbols")
        )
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
                f"{cj}: recordings[{j}] has unknown experiment {exp!r}; use one of "
                f"{', '.join(map(repr, EXPERIMENTS))}"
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
    if slider:
        _check_slider(cj, params, out)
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
