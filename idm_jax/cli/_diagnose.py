"""``idm diagnose CASE_DIR --report report.json [--plots DIR]``: name the missing physics."""

from __future__ import annotations

import sys
from pathlib import Path

from . import CLIError
from ._common import (
    check_out_dir,
    check_out_path,
    report_meta,
    save_figures,
    start_work,
    write_json,
)


def add_parser(sub):
    p = sub.add_parser(
        "diagnose",
        help="find where the paper's model misses a case and name the missing physics",
        description="Fit the paper's model to every recording of a case folder, locate the "
        "residual (recording, drive phase, stick/slip), rank the effects of the "
        "library by a score test, refit the best, select by BIC and held-out error, "
        "and write the diagnosis report (plus the keys idm_jax_version and "
        "command).",
    )
    p.add_argument("case", type=Path, metavar="CASE_DIR", help="a case folder holding case.json")
    p.add_argument(
        "--report",
        type=Path,
        required=True,
        metavar="REPORT.json",
        help="where to write the report (refuses to overwrite without --force)",
    )
    p.add_argument(
        "--plots",
        type=Path,
        default=None,
        metavar="DIR",
        help="write before/after fits, residuals and where they live as PNGs here",
    )
    p.add_argument(
        "--max-effects", type=int, default=2, metavar="K", help="add at most K effects (default 2)"
    )
    p.add_argument(
        "--effects",
        default=None,
        metavar="NAMES",
        help="comma-separated candidate effects (default: the whole vocabulary)",
    )
    p.add_argument(
        "--no-learn",
        action="store_true",
        help="when the residual is unmodelled, do not fit a learned (neural) term",
    )
    p.add_argument(
        "--sensor-offset",
        choices=("auto", "none", "constant", "drift", "case"),
        default="drift",
        help="the sensor's zero in every fit: drift (the default) an unknown offset and "
        "linear drift in every recording; auto: the drift in fixed-body recordings and "
        "an offset in stepping runs; constant or none for every recording; case: what "
        "case.json's recordings say",
    )
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument(
        "--force",
        action="store_true",
        help="overwrite --report and the plots if they exist (never an input file)",
    )
    p.set_defaults(run=run_diagnose)


def _inputs(case) -> set[Path]:
    files = {(case.path / "case.json").resolve()}
    files |= {(case.path / r.name).resolve() for r in case.recordings}
    return files


LEARNED_PLOT = "learned_term.png"
SLIDER_PLOT = "slider_fit.png"


def _diagnose_slider(args, case, report, inputs) -> int:
    """A spring-slider case: its own baseline (LuGre) and candidate (aging)."""
    import time

    from ..slider import diagnose as diagnose_slider, plot as plot_slider

    if args.plots is not None:
        check_out_dir(args.plots, (SLIDER_PLOT,), args.force, inputs)
    start_work(args)
    t0 = time.perf_counter()
    say = None if args.quiet else (lambda msg: print(f"[slider] {msg}", file=sys.stderr))
    d = diagnose_slider(case, progress=say)
    write_json(report, {**d, **report_meta(args)})
    print(d["verdict"])
    print(f"report: {report}  ({time.perf_counter() - t0:.0f} s)")
    if args.plots is not None:
        files = save_figures({SLIDER_PLOT: plot_slider(case, d)}, args.plots)
        print("plots: " + ", ".join(str(f) for f in files))
    sys.stdout.flush()
    return 0


def run_diagnose(args):
    from .. import effects as E
    from ..diagnose import PLOT_FILES, diagnose, plot
    from ..io import read_case

    if args.max_effects < 0:
        raise CLIError("--max-effects must be >= 0")
    cands = None
    if args.effects:
        cands = [c.strip() for c in args.effects.split(",") if c.strip()]
        for c in cands:
            E.get_effect(c)  # a clear error for an unknown name
    case = read_case(args.case)
    inputs = _inputs(case)
    report = check_out_path(args.report, args.force, inputs, option="--report")
    if case.recordings[0].experiment == "spring_slider":
        return _diagnose_slider(args, case, report, inputs)
    learn_opts = {}
    if args.plots is not None:
        names = PLOT_FILES + (() if args.no_learn else (LEARNED_PLOT,))
        pdir = check_out_dir(args.plots, names, args.force, inputs)
        if not args.no_learn:
            learn_opts = {"plot_path": pdir / LEARNED_PLOT}
    start_work(args)
    d = diagnose(
        case,
        candidates=cands,
        max_effects=args.max_effects,
        progress=not args.quiet,
        learn=not args.no_learn,
        learn_options=learn_opts,
        sensor_offset=None if args.sensor_offset == "case" else args.sensor_offset,
    )
    write_json(report, {**d.report(), **report_meta(args)})
    print(d.verdict())
    print(f"report: {report}  ({d.time_s:.0f} s)")
    if args.plots is not None:
        files = save_figures(plot(d), args.plots)
        if (args.plots / LEARNED_PLOT).exists() and learn_opts:
            files.append(args.plots / LEARNED_PLOT)
        print("plots: " + ", ".join(str(f) for f in files))
    sys.stdout.flush()
    return 0
