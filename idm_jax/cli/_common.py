"""Options and helpers shared by the ``idm`` subcommands.

Nothing heavy at import time (no JAX, no NumPy): the parser is built from these
helpers before any command runs.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Iterable

if TYPE_CHECKING:
    import numpy as np

    from .._params import IDMParams


def add_drive_options(p: argparse.ArgumentParser) -> None:
    """--waveform/--p/--direction/--amplitude/--period/--rise/--cycles/--waveform-file."""
    g = p.add_argument_group("drive")
    g.add_argument(
        "--waveform",
        choices=["ellipse", "triangle", "superellipse"],
        default="ellipse",
        help="drive shape (default: ellipse)",
    )
    g.add_argument(
        "--p", type=float, default=None, help="superellipse exponent (ellipse 2, triangle 1)"
    )
    g.add_argument("--direction", choices=["forward", "backward"], default="forward")
    g.add_argument(
        "--amplitude", type=float, default=100.0, metavar="V", help="V_max [V] (default 100)"
    )
    g.add_argument(
        "--period", type=float, default=3e-3, metavar="T", help="period [s] (default 3e-3)"
    )
    g.add_argument(
        "--rise", type=float, default=5e-4, metavar="TR", help="rise time [s] (default 5e-4)"
    )
    g.add_argument(
        "--cycles", type=int, default=10, metavar="N", help="number of periods (default 10)"
    )
    g.add_argument(
        "--waveform-file",
        type=Path,
        default=None,
        metavar="CSV",
        help="replay one period of a waveform from a CSV with columns t,V (SI units)",
    )


def add_set_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a model parameter (by its symbol in the documentation's "
        "parameter table), e.g. --set alpha=0 (repeatable)",
    )
    p.add_argument(
        "--literal-bouc-wen",
        action="store_true",
        help="the paper's Bouc-Wen values read literally (alpha=10, beta=0.06, "
        "gamma=-0.06: the drive then steps backwards, docs/model.md defect "
        "3) instead of the defaults scaled to its 9.4 %% loss",
    )


def parse_sets(items) -> dict[str, float]:
    from .._params import PARAMETER_TABLE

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
    from .._params import LITERAL_BOUC_WEN, IDMParams

    base = dict(LITERAL_BOUC_WEN) if getattr(args, "literal_bouc_wen", False) else {}
    return IDMParams(**{**base, **parse_sets(args.set)})


def read_waveform_csv(path: Path):
    """One period of a waveform (columns t,V) as a periodic sampled waveform."""
    import numpy as np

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

    if args.waveform_file is not None:
        return read_waveform_csv(args.waveform_file)
    p = {"ellipse": 2.0, "triangle": 1.0}.get(args.waveform, 2.0)
    if args.p is not None:
        if args.waveform != "superellipse":
            raise ValueError("--p applies to --waveform superellipse only")
        p = args.p
    return waveforms.superellipse(
        p=p, direction=args.direction, V_max=args.amplitude, T=args.period, t_r=args.rise
    )


def start_work(args) -> None:
    """Mark the end of a command's checks: an error raised from here on is a failure of
    the work (exit status 1), not a usage error (2)."""
    args.work_started = True


def check_out_path(
    path: Path, overwrite: bool = False, inputs: Iterable[Path] = (), option: str = "--out"
) -> Path:
    """Validate an output file before any work: never an input, not an existing file
    without ``--force``, not a folder, not below a file. Creates nothing (the writer
    creates the parent folder)."""
    from . import CLIError

    path = Path(path)
    rp = path.resolve()
    if rp in {Path(q).resolve() for q in inputs}:
        raise CLIError(
            f"{option} {path} is an input file: refusing to overwrite it; choose another path"
        )
    if path.is_dir():
        raise CLIError(f"{option} {path} is a folder, not a file")
    if path.exists() and not overwrite:
        raise CLIError(
            f"{path} exists: refusing to overwrite it (pass --force or choose another path)"
        )
    for parent in path.parents:  # the first existing ancestor must be a folder
        if parent.exists():
            if not parent.is_dir():
                raise CLIError(f"{option} {path}: {parent} is a file, not a folder")
            break
    return path


def check_out_dir(
    folder: Path,
    names: Iterable[str],
    overwrite: bool = False,
    inputs: Iterable[Path] = (),
    option: str = "--plots",
) -> Path:
    """Validate an output folder and the files `names` to be written in it."""
    from . import CLIError

    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise CLIError(f"{option} {folder} exists and is not a folder")
    for name in names:
        q = folder / name
        if q.resolve() in {Path(p).resolve() for p in inputs}:
            raise CLIError(f"{option} would overwrite the input {q}: choose another folder")
        if q.exists() and not overwrite:
            raise CLIError(
                f"{q} exists: refusing to overwrite it (pass --force or choose another folder)"
            )
    return folder


def check_distinct(**paths) -> None:
    """Two outputs of one command must be different files."""
    from . import CLIError

    seen: dict[Path, str] = {}
    for opt, p in paths.items():
        if p is None:
            continue
        rp = Path(p).resolve()
        if rp in seen:
            raise CLIError(f"--{seen[rp]} and --{opt} must be different files")
        seen[rp] = opt


def write_json(path: Path, obj, **kw) -> None:
    import json

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=2, **kw) + "\n")


def report_meta(args) -> dict[str, str]:
    """What every report records of its making: the package version and the command."""
    from . import command_line, version

    return {
        "idm_jax_version": version(),
        "command": getattr(args, "command_line", None) or command_line(),
    }


def save_figures(figures: dict, folder: Path, dpi: int = 110) -> list[Path]:
    """Save ``{file name: matplotlib Figure}`` into `folder` (checked beforehand)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name, fig in figures.items():
        path = folder / name
        fig.savefig(path, dpi=dpi)
        out.append(path)
    return out


def write_csv(path: Path, columns: dict[str, np.ndarray]) -> None:
    import numpy as np

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    names = list(columns)
    arr = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    np.savetxt(path, arr, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
