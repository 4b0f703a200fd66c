"""Options and helpers shared by the ``idm`` subcommands."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .._params import PARAMETER_TABLE, IDMParams


def add_drive_options(p: argparse.ArgumentParser) -> None:
    """--waveform/--p/--direction/--amplitude/--period/--rise/--cycles/--waveform-file."""
    g = p.add_argument_group("drive")
    g.add_argument("--waveform", choices=["ellipse", "triangle", "superellipse"], default="ellipse",
                   help="drive shape (default: ellipse)")
    g.add_argument("--p", type=float, default=None, help="superellipse exponent (ellipse 2, triangle 1)")
    g.add_argument("--direction", choices=["forward", "backward"], default="forward")
    g.add_argument("--amplitude", type=float, default=100.0, metavar="V", help="V_max [V] (default 100)")
    g.add_argument("--period", type=float, default=3e-3, metavar="T", help="period [s] (default 3e-3)")
    g.add_argument("--rise", type=float, default=5e-4, metavar="TR", help="rise time [s] (default 5e-4)")
    g.add_argument("--cycles", type=int, default=10, metavar="N", help="number of periods (default 10)")
    g.add_argument("--waveform-file", type=Path, default=None, metavar="CSV",
                   help="replay one period of a waveform from a CSV with columns t,V (SI units)")


def add_set_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a parameter of MODEL.md's table, e.g. --set alpha=0 (repeatable)")


def parse_sets(items) -> dict[str, float]:
    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--set expects NAME=VALUE, got {item!r}")
        name, value = item.split("=", 1)
        name = name.strip()
        if name not in PARAMETER_TABLE:
            raise ValueError(
                f"--set {name}: unknown parameter; known symbols: {', '.join(PARAMETER_TABLE)}"
            )
        try:
            out[name] = float(value)
        except ValueError:
            raise ValueError(f"--set {name}={value}: {value!r} is not a number") from None
    return out


def params_from_args(args) -> IDMParams:
    return IDMParams(**parse_sets(args.set))


def read_waveform_csv(path: Path):
    """One period of a waveform (columns t,V) as a periodic sampled waveform."""
    from .. import waveforms
    from ..io import DataError

    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such waveform file")
    with open(path) as fh:
        lines = [ln for ln in fh.read().splitlines() if ln.strip() and not ln.startswith("#")]
    if not lines:
        raise DataError(f"{path}: empty waveform file; it needs a header t,V and samples")
    header = [h.strip() for h in lines[0].split(",")]
    if "t" not in header or "V" not in header:
        raise DataError(f"{path}: the header {header} needs columns t and V")
    try:
        data = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    except ValueError as exc:
        raise DataError(f"{path}: {exc}") from None
    if data.ndim != 2 or data.shape[0] < 2:
        raise DataError(f"{path}: a waveform needs at least two samples")
    t, V = data[:, header.index("t")], data[:, header.index("V")]
    return waveforms.sampled(t, V, periodic=True)


def waveform_from_args(args):
    from .. import waveforms

    if getattr(args, "waveform_file", None) is not None:
        return read_waveform_csv(args.waveform_file)
    p = {"ellipse": 2.0, "triangle": 1.0}.get(args.waveform, 2.0)
    if args.p is not None:
        if args.waveform != "superellipse":
            raise ValueError("--p applies to --waveform superellipse only")
        p = args.p
    return waveforms.superellipse(p=p, direction=args.direction, V_max=args.amplitude,
                                  T=args.period, t_r=args.rise)


def check_out_path(path: Path, overwrite: bool = False) -> Path:
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists: refusing to overwrite it (pass --force or choose another path)")
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def write_csv(path: Path, columns: dict[str, np.ndarray]) -> None:
    names = list(columns)
    arr = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    np.savetxt(path, arr, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
