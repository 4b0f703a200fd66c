"""``idm optimize-waveform``: design a drive waveform by gradient descent."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

from ._common import (
    add_set_option,
    check_distinct,
    check_out_path,
    params_from_args,
    report_meta,
    start_work,
    write_csv,
    write_json,
)


def add_parser(sub):
    p = sub.add_parser(
        "optimize-waveform",
        help="optimise the drive waveform for the fastest stepping (gradient descent)",
        description=(
            "Maximise the IDM's mean velocity after the start-up transient by gradient "
            "descent (adam) through the diffrax solve, within a family of waveforms and "
            "under the given constraints. Writes one period as CSV t,V (replay it with "
            "`idm simulate --waveform-file`) and a JSON report."
        ),
    )
    p.add_argument("--direction", choices=["forward", "backward"], default="forward")
    p.add_argument(
        "--family",
        choices=["superellipse", "freeform"],
        default="superellipse",
        help="superellipse (p, t_r/T, V_max, T) or freeform (Fourier series)",
    )
    c = p.add_argument_group("constraints")
    c.add_argument(
        "--amplitude-limit",
        type=float,
        default=200.0,
        metavar="V",
        help="|V| <= V [V] (default 200, the amplifier)",
    )
    c.add_argument(
        "--v-min", type=float, default=0.0, metavar="V", help="V >= V_MIN [V] (default 0)"
    )
    c.add_argument(
        "--slew-limit",
        type=float,
        default=None,
        metavar="V_PER_S",
        help="|dV/dt| <= limit [V/s] (default: none)",
    )
    per = c.add_mutually_exclusive_group()
    per.add_argument(
        "--period", type=float, default=None, metavar="T", help="fixed period [s] (default 3e-3)"
    )
    per.add_argument(
        "--free-period",
        action="store_true",
        help="optimise the period too (within --period-bounds)",
    )
    c.add_argument(
        "--period-bounds",
        type=float,
        nargs=2,
        default=(5e-4, 2e-2),
        metavar=("LO", "HI"),
        help="bounds of a free period [s]",
    )
    o = p.add_argument_group("optimiser")
    o.add_argument("--steps", type=int, default=30, help="adam iterations (default 30)")
    o.add_argument("--learning-rate", type=float, default=0.05, help="adam step (default 0.05)")
    o.add_argument(
        "--cycles",
        type=int,
        default=4,
        help="cycles simulated per objective evaluation (default 4)",
    )
    o.add_argument(
        "--skip", type=int, default=2, help="start-up cycles left out of the objective (default 2)"
    )
    o.add_argument("--harmonics", type=int, default=16, help="freeform: Fourier harmonics K")
    o.add_argument(
        "--mirrored",
        action="store_true",
        help="superellipse: use the opposite orientation, started at p = 0.5, "
        "t_r/T = 0.45 (steps about twice as far as the ellipse; see the map)",
    )
    o.add_argument(
        "--final-cycles",
        type=int,
        default=10,
        help="cycles of the final default-tolerance check (default 10)",
    )
    o.add_argument(
        "--samples", type=int, default=2000, help="samples of the written period (default 2000)"
    )
    add_set_option(p)
    p.add_argument("--out", required=True, type=Path, help="output CSV (one period, t,V)")
    p.add_argument("--report", required=True, type=Path, help="output JSON report")
    p.add_argument("--force", action="store_true", help="overwrite --out/--report")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(run=run_optimize)
    return p


def one_period_samples(waveform, n: int = 2000):
    """One period as (t, V): uniform in phase time (dense where the drive is steep),
    the corners included, ending at t = T with V = V(0) (a periodic table)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from ..design import _tau_span

    span = float(_tau_span(waveform, 1))
    tau = np.linspace(0.0, span, n + 1)
    corners = np.asarray(waveform.corners(1), dtype=float)
    tau = np.unique(np.concatenate([tau, corners[(corners >= 0) & (corners <= span)]]))
    d = jax.vmap(waveform.drive)(jnp.asarray(tau[:-1]))
    t = np.append(np.asarray(d.t), float(waveform.period))
    V = np.append(np.asarray(d.V), float(d.V[0]))
    keep = np.concatenate([[True], np.diff(t) > 0])
    return t[keep], V[keep]


def _check_args(args):
    from . import CLIError

    if args.steps < 0:
        raise CLIError(f"--steps must be >= 0, got {args.steps}")
    if not 0 <= args.skip < args.cycles:
        raise CLIError(f"need 0 <= --skip < --cycles, got {args.skip} and {args.cycles}")
    if args.final_cycles < 2:
        raise CLIError(f"--final-cycles must be >= 2, got {args.final_cycles}")
    if args.samples < 100:
        raise CLIError(f"--samples must be >= 100 to replay the waveform, got {args.samples}")
    if args.harmonics < 1:
        raise CLIError(f"--harmonics must be >= 1, got {args.harmonics}")
    if args.family == "freeform" and args.mirrored:
        raise CLIError("--mirrored applies to --family superellipse only")
    check_distinct(out=args.out, report=args.report)


def run_optimize(args):
    _check_args(args)
    out = check_out_path(args.out, args.force)
    report = check_out_path(args.report, args.force, option="--report")
    import numpy as np

    from .. import design as D
    from ._common import read_waveform_csv

    params = params_from_args(args)
    period = None if args.free_period else (args.period if args.period is not None else 3e-3)
    cons = D.Constraints(
        v_limit=args.amplitude_limit,
        v_min=args.v_min,
        slew_limit=args.slew_limit,
        period=period,
        period_bounds=tuple(args.period_bounds),
    )
    if args.family == "freeform":
        kw = {"K": args.harmonics}
    else:
        kw = {"mirrored": True, "start": (0.5, 0.45, 100.0, 3e-3)} if args.mirrored else {}
    notes = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        family = D.make_family(args.family, args.direction, cons, **kw)
    for w in caught:
        notes.append(str(w.message))
        print(f"note: {w.message}", file=sys.stderr)

    start_work(args)
    log = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
    log(
        f"optimising a {args.direction} {args.family} drive: {args.steps} adam steps, "
        f"{args.cycles} cycles per evaluation (first call compiles, ~30 s)"
    )
    best = [-np.inf]

    def progress(i, rec):
        T = rec.get("T", None) if args.free_period else None
        best[0] = max(best[0], rec["objective"])
        log(
            f"  iter {i:3d}/{args.steps}  mean velocity {rec['mean_velocity'] * 1e3:+.5f} mm/s"
            f"  best {best[0] * 1e3:.5f} mm/s  |grad| {rec['grad_norm']:.3g}"
            f"  ({rec['seconds']:.1f} s)" + ("" if T is None else f"  T {T:.4g} s")
        )

    res = D.optimize(
        family,
        params,
        steps=args.steps,
        learning_rate=args.learning_rate,
        cycles=args.cycles,
        skip=args.skip,
        callback=progress,
    )
    w = res.waveform
    check = cons.check(w)
    if not check["ok"]:  # by construction this cannot happen; never write a bad drive
        raise D.DesignError(f"the optimised waveform violates the constraints: {check}")
    skip_final = min(args.skip, args.final_cycles - 1)
    log(f"final check: {args.final_cycles} cycles at the default tolerance")
    final = D.step_per_cycle(params, w, args.final_cycles, skip_final)
    t, V = one_period_samples(w, args.samples)
    write_csv(out, {"t": t, "V": V})
    replay = D.step_per_cycle(params, read_waveform_csv(out), args.final_cycles, skip_final)
    start_w = family.waveform(family.init())
    start = D.step_per_cycle(params, start_w, args.final_cycles, skip_final)
    rep = {
        **report_meta(args),
        "family": args.family,
        "direction": args.direction,
        "constraints": {
            "amplitude_limit": cons.v_limit,
            "v_min": cons.v_min,
            "slew_limit": cons.slew_limit,
            "period": cons.period,
            "period_bounds": list(cons.period_bounds),
        },
        "parameters": {k: float(v) for k, v in params.to_floats().items()},
        "overrides": [s for s in args.set],
        "optimizer": {
            "method": "adam",
            "steps": args.steps,
            "learning_rate": args.learning_rate,
            "cycles": args.cycles,
            "skip": args.skip,
            "rtol": D.FAST_SOLVER.rtol,
            "atol": D.FAST_SOLVER.atol,
            "seconds": res.seconds,
        },
        "history": res.history,
        "objective_history": [h["objective"] for h in res.history],
        "start": {
            "waveform": _describe(family, family.init()),
            "step_per_cycle": start["step_per_cycle"],
            "mean_velocity": start["mean_velocity"],
        },
        "waveform": _describe(family, res.theta),
        "final": {
            "step_per_cycle": final["step_per_cycle"],
            "mean_velocity": final["mean_velocity"],
            "steps": final["steps"],
            "cycles": final["cycles"],
            "skip": final["skip"],
            "definition": "mean x1 advance per period over cycles skip..cycles, "
            "default solver tolerance (rtol = atol = 1e-8)",
            "step_per_cycle_replayed": replay["step_per_cycle"],
        },
        "constraint_check": check,
        "csv": {"file": str(out), "samples": int(t.size)},
        "notes": notes,
    }
    write_json(report, rep, default=float)
    log(f"start : {start['step_per_cycle'] * 1e6:+.5f} um/cycle")
    log(
        f"final : {final['step_per_cycle'] * 1e6:+.5f} um/cycle "
        f"({final['mean_velocity'] * 1e3:+.5f} mm/s); replayed from {out.name}: "
        f"{replay['step_per_cycle'] * 1e6:+.5f} um/cycle"
    )
    log(f"wrote {out} ({t.size} samples) and {report}")
    return 0


def _describe(family, theta):
    import numpy as np

    d = family.describe(theta)
    return {k: (float(v) if isinstance(v, (int, float, np.floating)) else v) for k, v in d.items()}
