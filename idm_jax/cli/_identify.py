"""``idm identify CASE_DIR --report fit.json``: fit the model to a case's recordings."""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

HYSTERESIS = ("alpha", "beta", "gamma")
FRICTION = ("mu_s", "mu_k", "sigma0", "sigma1", "v_s")


def add_parser(sub):
    p = sub.add_parser(
        "identify",
        help="fit hysteresis and friction parameters to a case's recordings",
        description=(
            "Fit the IDM's parameters to the recordings of a case (DATA.md). By default the "
            "Bouc-Wen parameters (alpha, beta, gamma) and, when the case has stepping "
            "recordings, the friction parameters (mu_s, mu_k, sigma0, sigma1, v_s), all "
            "recordings jointly, by Levenberg-Marquardt; parameters listed in case.json "
            "stay fixed. Writes a JSON report with values, standard errors, RMSE per "
            "recording and warnings about what the data cannot determine."
        ),
    )
    p.add_argument("case", type=Path, metavar="CASE_DIR", help="case folder with case.json")
    p.add_argument("--report", type=Path, required=True, metavar="FIT_JSON",
                   help="where to write the JSON report")
    p.add_argument("--plots", type=Path, default=None, metavar="DIR",
                   help="folder for fit-vs-data plots (PNG), one per recording")
    p.add_argument("--method", choices=["least-squares", "adaptive"], default="least-squares",
                   help="batch least squares (default) or the paper's adaptive projection "
                        "law (fixed_body recordings, hysteresis only)")
    p.add_argument("--free", default=None, metavar="NAMES",
                   help="comma-separated parameters to fit instead of the default set")
    p.add_argument("--start", action="append", default=[], metavar="NAME=VALUE",
                   help="start value of a fitted parameter (default: MODEL.md's value), "
                        "repeatable")
    p.add_argument("--max-steps", type=int, default=50, metavar="N",
                   help="Levenberg-Marquardt step limit (default 50)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--force", action="store_true",
                   help="overwrite an existing report or plot (never an input file)")
    p.set_defaults(run=run_identify)
    return p


def _finite_or_none(x):
    x = float(x)
    return x if math.isfinite(x) else None


def _inputs(case):
    files = [case.path / "case.json"] + [case.path / r.name for r in case.recordings]
    return {Path(f).resolve() for f in files}


def _check_output(path: Path, inputs, force: bool):
    from . import CLIError

    rp = Path(path).resolve()
    if rp in inputs:
        raise CLIError(f"{path} is an input file of the case: refusing to overwrite it; "
                       f"choose another --report/--plots path")
    if rp.exists() and not force:
        raise CLIError(f"{path} exists: refusing to overwrite it (pass --force or choose "
                       f"another path)")


def _default_free(case, method):
    kinds = {r.experiment for r in case.recordings}
    free = list(HYSTERESIS)
    notes = []
    if method == "least-squares":
        if "stepping" in kinds:
            free += list(FRICTION)
        else:
            notes.append("the case has no stepping recordings: the friction parameters "
                         "(mu_s, mu_k, sigma0, sigma1, v_s) do not act on a fixed body and "
                         "were not fitted")
    known = [n for n in free if n in case.parameters]
    if known:
        notes.append(f"kept fixed at the values given in case.json: {', '.join(known)}")
    return [n for n in free if n not in case.parameters], notes


def run_identify(args):
    from .. import IDMParams
    from ..io import read_case
    from . import CLIError

    case = read_case(args.case)
    inputs = _inputs(case)
    _check_output(args.report, inputs, args.force)
    from ._common import parse_sets

    starts = parse_sets(args.start)
    clash = sorted(set(starts) & set(case.parameters))
    if clash:
        raise CLIError(f"--start {', '.join(clash)}: fixed by case.json, not fitted")
    params = IDMParams(**{**case.parameters, **starts})
    if args.free:
        free = [n.strip() for n in args.free.split(",") if n.strip()]
        notes = []
    else:
        free, notes = _default_free(case, args.method)
    if not free:
        raise CLIError("nothing to fit: every default parameter is fixed in case.json; "
                       "name some with --free")
    t0 = time.perf_counter()
    if args.method == "adaptive":
        report, predictions = _adaptive(case, params, free, notes, args)
    else:
        report, predictions = _least_squares(case, params, free, notes, args)
    report["time_s"] = time.perf_counter() - t0
    report["case"] = str(args.case)
    args.report.parent.mkdir(parents=True, exist_ok=True)
    args.report.write_text(json.dumps(report, indent=2) + "\n")
    _print_summary(report)
    if args.plots is not None:
        _plots(case, predictions, args.plots, inputs, args.force, report)
    print(f"wrote {args.report}")
    return 0


def _least_squares(case, params, free, notes, args):
    from ..fit import FitError, fit

    try:
        res = fit(params, case.recordings, free, max_steps=args.max_steps,
                  progress=not args.quiet, throw=False)
    except FitError as exc:
        from . import CLIError

        raise CLIError(str(exc)) from None
    warnings = notes + list(res.warnings)
    if any(v is None for v in map(_finite_or_none, res.stderr.values())):
        warnings.append("some standard errors are infinite (written as null): the data do "
                        "not constrain those parameters at all")
    report = {
        "params": {n: {"value": res.values[n], "stderr": _finite_or_none(res.stderr[n])}
                   for n in res.names},
        "rmse": {k: float(v) for k, v in res.rmse.items()},
        "warnings": warnings,
        "method": "least-squares",
        "rmse_total": res.rmse_total,
        "n_iter": res.n_iter,
        "success": bool(res.success),
        "n_data": res.n_data,
        "corr": {"names": list(res.names),
                 "matrix": [[_finite_or_none(c) for c in row] for row in res.corr]},
        "fixed": {k: float(v) for k, v in case.parameters.items()},
    }
    return report, res.predictions


def _adaptive(case, params, free, notes, args):
    from .. import simulate_fixed_body
    from ..adaptive import AdaptiveError, adaptive_identify
    from . import CLIError

    fixed = case.by_experiment("fixed_body")
    if not fixed:
        raise CLIError("--method adaptive needs fixed_body recordings (eq. 6); this case has "
                       "none: use --method least-squares")
    extra = [n for n in free if n not in HYSTERESIS]
    warnings = list(notes)
    if extra:
        warnings.append(f"the adaptive law identifies alpha, beta, gamma only; ignored: "
                        f"{', '.join(extra)}")
    if len(fixed) < len(case.recordings):
        warnings.append("the adaptive law uses the fixed_body recordings only; stepping "
                        "recordings were not used")
    estimates = []
    for rec in fixed:
        try:
            res = adaptive_identify(rec, params, passes=3)
        except AdaptiveError as exc:
            raise CLIError(f"{rec.name}: {exc}") from None
        n = res.theta.shape[0]
        tail = res.theta[-max(n // 5, 1):]
        estimates.append((res.theta[-1], tail.std(axis=0)))
        if res.projected:
            warnings.append(f"{rec.name}: the projection onto |theta| <= M_theta acted: the "
                            f"estimate may be held at the ball's surface")
    vals = np.mean([e[0] for e in estimates], axis=0)
    spread = np.sqrt(np.mean([e[1] ** 2 for e in estimates], axis=0))
    warnings.append("adaptive 'stderr' is the spread of the tracked estimate over the last "
                    "20 % of the (3x repeated) record, not a statistical standard error")
    fitted = params.replace(**dict(zip(HYSTERESIS, map(float, vals))))
    rmse, preds = {}, {}
    for rec in fixed:
        w = rec.waveform()
        tr = simulate_fixed_body(fitted, w, rec.cycles(), ts=rec.t - rec.t[0])
        preds[rec.name] = np.asarray(tr.xp)
        rmse[rec.name] = float(np.sqrt(np.mean((preds[rec.name] - rec.x) ** 2)))
    allres = np.concatenate([preds[r.name] - r.x for r in fixed])
    report = {
        "params": {n: {"value": float(v), "stderr": float(s)}
                   for n, v, s in zip(HYSTERESIS, vals, spread) if n in free},
        "rmse": rmse,
        "warnings": warnings,
        "method": "adaptive",
        "rmse_total": float(np.sqrt(np.mean(allres**2))),
        "fixed": {k: float(v) for k, v in case.parameters.items()},
    }
    return report, preds


def _print_summary(report):
    print(f"method: {report['method']}, rmse over all recordings: "
          f"{report['rmse_total'] * 1e9:.3f} nm")
    for n, d in report["params"].items():
        s = d["stderr"]
        print(f"  {n:>8s} = {d['value']: .6g} +- {s:.3g}" if s is not None
              else f"  {n:>8s} = {d['value']: .6g} +- inf")
    for k, v in report["rmse"].items():
        print(f"  rmse {k}: {v * 1e9:.3f} nm")
    for w in report["warnings"]:
        print(f"warning: {w}", file=sys.stderr)


def _plots(case, predictions, folder: Path, inputs, force, report):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    for rec in case.recordings:
        if rec.name not in predictions:
            continue
        out = folder / (Path(rec.name).stem + "_fit.png")
        _check_output(out, inputs, force)
        pred = predictions[rec.name]
        t = (rec.t - rec.t[0]) * 1e3
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True,
                                     gridspec_kw={"height_ratios": [3, 1.4]})
        a1.plot(t, rec.x * 1e6, ".", ms=2.5, color="0.5", label="data")
        a1.plot(t, pred * 1e6, "-", lw=1.2, color="C0", label=f"fit ({report['method']})")
        a1.set_ylabel("x [um]")
        a1.set_title(f"{rec.name} ({rec.experiment}): rmse "
                     f"{report['rmse'][rec.name] * 1e9:.2f} nm")
        a1.legend(loc="best")
        a2.plot(t, (pred - rec.x) * 1e9, lw=0.8, color="C3")
        a2.set_ylabel("fit - data [nm]")
        a2.set_xlabel("t [ms]")
        fig.tight_layout()
        fig.savefig(out, dpi=110)
        plt.close(fig)
        print(f"wrote {out}")
