"""``idm identify CASE_DIR --report fit.json``: identify the model from a case's recordings."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from ._common import check_out_dir, check_out_path, report_meta, start_work, write_json

ADAPTIVE = ("alpha", "beta", "gamma")


def add_parser(sub):
    p = sub.add_parser(
        "identify",
        help="identify hysteresis and friction parameters from a case's recordings",
        description=(
            "Identify the IDM's parameters from the recordings of a case "
            "(docs/data-formats.md), with no start values needed: a staged multi-start "
            "search (hysteresis on the fixed-body records, then friction on the stepping "
            "ones, then everything jointly; docs/identification.md). By default every "
            "parameter that the recordings excite is fitted (d33, c_p, alpha, beta, gamma "
            "and, with stepping records, mu_s, mu_k, sigma0, sigma1, sigma2, v_s) except "
            "those case.json gives. Writes a JSON report: values, standard errors, the "
            "parameters the data determine, RMS residual and noise estimate per "
            "recording. Exits 1 when the fit does not converge to the noise (the report "
            "is written all the same) unless --allow-unconverged."
        ),
    )
    p.add_argument("case", type=Path, metavar="CASE_DIR", help="case folder with case.json")
    p.add_argument(
        "--report",
        type=Path,
        required=True,
        metavar="FIT_JSON",
        help="where to write the JSON report",
    )
    p.add_argument(
        "--plots",
        type=Path,
        default=None,
        metavar="DIR",
        help="folder for fit-vs-data plots (PNG), one per recording",
    )
    p.add_argument(
        "--method",
        choices=["least-squares", "adaptive", "adaptive-filtered"],
        default="least-squares",
        help="staged multi-start least squares (default), the paper's adaptive "
        "projection law on h from eq. 6 (adaptive), or the same law on the filtered "
        "model that takes no derivative of x_p (adaptive-filtered); the adaptive "
        "methods use the fixed_body recordings and fit alpha/beta/gamma only",
    )
    p.add_argument(
        "--free",
        default=None,
        metavar="NAMES",
        help="comma-separated parameters to fit instead of the default set",
    )
    p.add_argument(
        "--fix",
        default=None,
        metavar="NAMES",
        help="comma-separated parameters to hold at their start values (taken "
        "out of the default set)",
    )
    p.add_argument(
        "--start",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a start value for a fitted parameter (one more start point, tried "
        "beside the search's), or the value of a --fix'ed one; repeatable",
    )
    p.add_argument(
        "--starts",
        type=int,
        default=32,
        metavar="N",
        help="start points screened per stage (default 32)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the start points (default 0)")
    p.add_argument(
        "--drive",
        choices=["auto", "drive", "held", "linear"],
        default="auto",
        help="how the command reaches the PE: the analytic drive object, the V "
        "column held by the DA converter, or interpolated; auto (default) "
        "lets the data decide",
    )
    p.add_argument(
        "--max-steps",
        type=int,
        default=60,
        metavar="N",
        help="step limit of each Levenberg-Marquardt run (default 60)",
    )
    p.add_argument(
        "--sensor-offset",
        choices=("case", "none", "constant", "drift"),
        default="case",
        help="the sensor's zero: what case.json's recordings say (case, the default; "
        "none unless they say otherwise), or for every recording an unknown offset "
        "(constant) or offset and linear drift (drift), solved for in the fit",
    )
    p.add_argument(
        "--allow-unconverged",
        action="store_true",
        help="exit 0 even when the fit did not converge to the noise",
    )
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument(
        "--force",
        action="store_true",
        help="overwrite an existing report or plot (never an input file)",
    )
    p.set_defaults(run=run_identify)
    return p


def _finite_or_none(x):
    x = float(x)
    return x if math.isfinite(x) else None


def _names(text):
    return [n.strip() for n in text.split(",") if n.strip()] if text else []


def _check(args, case):
    """Every check that needs no fit: names, values, output paths."""
    from .._params import PARAMETER_TABLE
    from ..identification import default_free
    from . import CLIError
    from ._common import parse_sets

    if args.starts < 1:
        raise CLIError(f"--starts must be a positive integer, got {args.starts}")
    if args.max_steps < 1:
        raise CLIError(f"--max-steps must be a positive integer, got {args.max_steps}")
    inputs = [case.path / "case.json"] + [case.path / r.name for r in case.recordings]
    check_out_path(args.report, args.force, inputs, option="--report")
    if args.plots is not None:
        check_out_dir(
            args.plots,
            [Path(r.name).stem + "_fit.png" for r in case.recordings],
            args.force,
            inputs,
        )
    for n in _names(args.free) + _names(args.fix):
        if n not in PARAMETER_TABLE:
            raise CLIError(f"{n}: unknown parameter; known symbols: {', '.join(PARAMETER_TABLE)}")
    known = dict(case.parameters)
    fixed = _names(args.fix)
    if args.free:
        free = _names(args.free)
    else:
        free = list(default_free(case.recordings, known))
    free = [n for n in free if n not in fixed]
    if args.method != "least-squares":
        free = [n for n in free if n in ADAPTIVE]
    clash = sorted(set(free) & set(known))
    if clash:
        raise CLIError(
            f"{', '.join(clash)}: given in case.json, so not fitted; drop them from --free"
        )
    if not free:
        raise CLIError(
            "nothing to fit: every parameter is fixed (case.json or --fix); name some with --free"
        )
    starts = parse_sets(args.start)
    stray = sorted(set(starts) - set(free) - set(fixed))
    if stray:
        raise CLIError(
            f"--start {', '.join(stray)}: not fitted (give it in case.json, or "
            f"free it with --free, or hold it with --fix)"
        )
    return free, fixed, starts, known


def run_identify(args):
    from ..io import read_case

    case = read_case(args.case)
    if args.sensor_offset != "case":
        import dataclasses

        recs = [dataclasses.replace(r, sensor_offset=args.sensor_offset) for r in case.recordings]
        case = dataclasses.replace(case, recordings=recs)
    free, fixed, starts, known = _check(args, case)
    start_work(args)
    from .._params import IDMParams

    params = IDMParams(**{**known, **{k: v for k, v in starts.items() if k in fixed}})
    extra = {k: v for k, v in starts.items() if k in free}
    t0 = time.perf_counter()
    if args.method != "least-squares":
        report, predictions = _adaptive(case, params, free, args)
    else:
        report, predictions = _least_squares(case, params, free, extra, args)
    report["time_s"] = time.perf_counter() - t0
    report["case"] = str(args.case)
    report.update(report_meta(args))
    write_json(args.report, report)
    _print_summary(report)
    if args.plots is not None:
        from ._common import save_figures

        for path in save_figures(_figures(case, predictions, report), args.plots):
            print(f"wrote {path}")
    print(f"wrote {args.report}")
    if not report.get("success", True) and not args.allow_unconverged:
        from . import CLIFailure

        raise CLIFailure(
            "the fit did not converge to the noise (see the warnings and "
            f"{args.report}); pass --allow-unconverged to accept it"
        )
    return 0


def _least_squares(case, params, free, extra, args):
    from ..fit import FitError
    from ..identification import identify
    from . import CLIFailure

    try:
        res = identify(
            case.recordings,
            params,
            free=free,
            known=case.parameters,
            n_starts=args.starts,
            seed=args.seed,
            drive=args.drive,
            max_steps=args.max_steps,
            progress=not args.quiet,
            extra_starts=[extra] if extra else (),
        )
    except FitError as exc:
        raise CLIFailure(str(exc)) from None
    f = res.fit
    warnings = list(res.warnings)
    if any(v is None for v in map(_finite_or_none, f.stderr.values())):
        warnings.append(
            "some standard errors are infinite (written as null): the data do "
            "not constrain those parameters at all"
        )
    report = {
        "params": {
            n: {"value": f.values[n], "stderr": _finite_or_none(f.stderr[n])} for n in f.names
        },
        "rmse": {k: float(v) for k, v in f.rmse.items()},
        "noise": {k: float(v) for k, v in res.noise.items()},
        "rmse_over_noise": {k: float(f.rmse[k] / res.noise[k]) for k in f.rmse},
        "success": bool(res.success),
        "status": f.status,
        "starts": int(res.starts),
        "determined": list(res.determined),
        "warnings": warnings,
        "method": "least-squares",
        "drive": res.drive,
        "rmse_total": f.rmse_total,
        "n_iter": f.n_iter,
        "n_data": f.n_data,
        "corr": {
            "names": list(f.names),
            "matrix": [[_finite_or_none(c) for c in row] for row in f.corr],
        },
        "fixed": {k: float(v) for k, v in case.parameters.items()},
        "start": {k: float(v) for k, v in f.start.items()},
        "stages": [
            {
                "stage": s.name,
                "free": list(s.free),
                "recordings": list(s.recordings),
                "starts": s.starts,
                "refined": s.refined,
                "drive": s.drive,
                "rmse": s.best_rmse,
                "time_s": s.time_s,
            }
            for s in res.stages
        ],
    }
    return report, f.predictions


def _adaptive(case, params, free, args):
    import numpy as np

    from .. import simulate_fixed_body
    from ..adaptive import AdaptiveError, adaptive_identify, filtered_identify
    from ..fit import noise_floor
    from . import CLIError, CLIFailure

    filtered = args.method == "adaptive-filtered"
    passes = 20 if filtered else 3
    fixed = case.by_experiment("fixed_body")
    if not fixed:
        raise CLIError(
            f"--method {args.method} needs fixed_body recordings (eq. 6); this case has "
            "none: use --method least-squares"
        )
    warnings = []
    if len(fixed) < len(case.recordings):
        warnings.append(
            "the adaptive law uses the fixed_body recordings only; stepping "
            "recordings were not used"
        )
    estimates = []
    for rec in fixed:
        try:
            if filtered:
                res = filtered_identify(rec, params, passes=passes)
            else:
                res = adaptive_identify(rec, params, passes=passes)
        except AdaptiveError as exc:
            raise CLIFailure(f"{rec.name}: {exc}") from None
        n = res.theta.shape[0]
        tail = res.theta[-max(n // 5, 1) :]
        estimates.append((res.theta[-1], tail.std(axis=0)))
        if res.projected:
            warnings.append(
                f"{rec.name}: the projection onto |theta| <= M_theta acted: the "
                f"estimate may be held at the ball's surface"
            )
    vals = np.mean([e[0] for e in estimates], axis=0)
    spread = np.sqrt(np.mean([e[1] ** 2 for e in estimates], axis=0))
    warnings.append(
        "adaptive 'stderr' is the spread of the tracked estimate over the last "
        f"20 % of the ({passes}x repeated) record, not a statistical standard error"
    )
    fitted = params.replace(**dict(zip(ADAPTIVE, map(float, vals))))
    rmse, preds, noise = {}, {}, {}
    for rec in fixed:
        tr = simulate_fixed_body(fitted, rec.waveform(), rec.cycles(), ts=rec.t - rec.t[0])
        preds[rec.name] = np.asarray(tr.xp)
        rmse[rec.name] = float(np.sqrt(np.mean((preds[rec.name] - rec.x) ** 2)))
        noise[rec.name] = noise_floor([preds[rec.name] - rec.x])
    allres = np.concatenate([preds[r.name] - r.x for r in fixed])
    report = {
        "params": {
            n: {"value": float(v), "stderr": float(s)}
            for n, v, s in zip(ADAPTIVE, vals, spread)
            if n in free
        },
        "rmse": rmse,
        "noise": noise,
        "success": True,
        "starts": 1,
        "determined": [],
        "warnings": warnings,
        "method": args.method,
        "rmse_total": float(np.sqrt(np.mean(allres**2))),
        "fixed": {k: float(v) for k, v in case.parameters.items()},
    }
    return report, preds


def _print_summary(report):
    print(
        f"method: {report['method']}, rmse over all recordings: "
        f"{report['rmse_total'] * 1e9:.3f} nm"
        + (f", {report['starts']} starts" if report.get("starts") else "")
    )
    det = set(report.get("determined", ()))
    for n, d in report["params"].items():
        s = d["stderr"]
        mark = "" if n in det or report["method"] != "least-squares" else "  (not determined)"
        print(
            f"  {n:>8s} = {d['value']: .6g} +- {s:.3g}{mark}"
            if s is not None
            else f"  {n:>8s} = {d['value']: .6g} +- inf{mark}"
        )
    for k, v in report["rmse"].items():
        nz = report.get("noise", {}).get(k)
        extra = f" ({v / nz:.2f} x its noise {nz * 1e9:.2f} nm)" if nz else ""
        print(f"  rmse {k}: {v * 1e9:.3f} nm{extra}")
    for w in report["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    if "success" in report:
        print(
            "converged to the noise" if report["success"] else "NOT converged to the noise",
            file=sys.stderr if not report["success"] else sys.stdout,
        )


def _figures(case, predictions, report) -> dict:
    """``{file name: Figure}``: data, fit and residual of every recording."""
    from matplotlib.figure import Figure

    out = {}
    for rec in case.recordings:
        if rec.name not in predictions:
            continue
        pred = predictions[rec.name]
        t = (rec.t - rec.t[0]) * 1e3
        fig = Figure(figsize=(8, 5.5))
        a1, a2 = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1.4]})
        a1.plot(t, rec.x * 1e6, ".", ms=2.5, color="0.5", label="data")
        a1.plot(t, pred * 1e6, "-", lw=1.2, color="C0", label=f"fit ({report['method']})")
        a1.set_ylabel("x [um]")
        a1.set_title(f"{rec.name} ({rec.experiment}): rmse {report['rmse'][rec.name] * 1e9:.2f} nm")
        a1.legend(loc="best")
        a2.plot(t, (pred - rec.x) * 1e9, lw=0.8, color="C3")
        a2.set_ylabel("fit - data [nm]")
        a2.set_xlabel("t [ms]")
        fig.tight_layout()
        out[Path(rec.name).stem + "_fit.png"] = fig
    return out
