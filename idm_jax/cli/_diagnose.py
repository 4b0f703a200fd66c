"""``idm diagnose CASE_DIR --report report.json [--plots DIR]``: name the missing physics."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from . import CLIError


def add_parser(sub):
    p = sub.add_parser(
        "diagnose", help="find where the paper's model misses a case and name the missing physics",
        description="Fit the paper's model to every recording of a case (DATA.md), locate the "
                    "residual (recording, drive phase, stick/slip), rank the effects of the "
                    "library by a score test, refit the best, select by BIC and held-out error, "
                    "and write DATA.md's diagnosis report.")
    p.add_argument("case", type=Path, metavar="CASE_DIR", help="a case folder holding case.json")
    p.add_argument("--report", type=Path, required=True, metavar="REPORT.json",
                   help="where to write the report (refuses to overwrite without --force)")
    p.add_argument("--plots", type=Path, default=None, metavar="DIR",
                   help="write before/after fits, residuals and where they live as PNGs here")
    p.add_argument("--max-effects", type=int, default=2, metavar="K",
                   help="add at most K effects (default 2)")
    p.add_argument("--effects", default=None, metavar="NAMES",
                   help="comma-separated candidate effects (default: the whole vocabulary)")
    p.add_argument("--no-learn", action="store_true",
                   help="when the residual is unmodelled, do not fit a learned (neural) term")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument("--force", action="store_true", help="overwrite --report if it exists")
    p.set_defaults(run=run_diagnose)


def _inputs(case) -> set[Path]:
    files = {(case.path / "case.json").resolve()}
    files |= {(case.path / r.name).resolve() for r in case.recordings}
    return files


def run_diagnose(args):
    from .. import effects as E
    from ..diagnose import diagnose, plot
    from ..io import read_case

    case = read_case(args.case)
    inputs = _inputs(case)
    report = Path(args.report)
    if report.resolve() in inputs:
        raise CLIError(f"--report {report} is an input of the case: refusing to overwrite it")
    if report.exists() and not args.force:
        raise FileExistsError(f"{report} exists: refusing to overwrite it (pass --force or "
                              f"choose another path)")
    if args.plots is not None:
        pdir = Path(args.plots)
        if pdir.exists() and not pdir.is_dir():
            raise CLIError(f"--plots {pdir} exists and is not a folder")
        for name in ("fits_and_residuals.png", "location_and_spectrum.png"):
            q = (pdir / name).resolve()
            if q in inputs:
                raise CLIError(f"--plots would overwrite the input {q}")
            if q.exists() and not args.force:
                raise FileExistsError(f"{q} exists: refusing to overwrite it (pass --force)")
    cands = None
    if args.effects:
        cands = [c.strip() for c in args.effects.split(",") if c.strip()]
        for c in cands:
            E.get_effect(c)  # a clear error for an unknown name
    if args.max_effects < 0:
        raise CLIError("--max-effects must be >= 0")
    learn_opts = ({"plot_path": Path(args.plots) / "learned_term.png"}
                  if args.plots is not None else {})
    d = diagnose(case, candidates=cands, max_effects=args.max_effects,
                 progress=not args.quiet, learn=not args.no_learn, learn_options=learn_opts)
    report.parent.mkdir(parents=True, exist_ok=True)
    report.write_text(json.dumps(d.report(), indent=2) + "\n")
    print(d.verdict())
    print(f"report: {report}  ({d.time_s:.0f} s)")
    if args.plots is not None:
        files = plot(d, args.plots)
        print("plots: " + ", ".join(str(f) for f in files))
    sys.stdout.flush()
    return 0
