"""``idm simulate`` and ``idm simulate-fixed``."""

from __future__ import annotations

from ._common import (
    add_drive_options,
    add_set_option,
    check_distinct,
    check_out_path,
    params_from_args,
    report_meta,
    start_work,
    waveform_from_args,
    write_csv,
    write_json,
)


def _add_outputs(p):
    p.add_argument(
        "--dt-save",
        type=float,
        default=None,
        metavar="DT",
        help="sample spacing of the output [s] (default: period/100)",
    )
    add_set_option(p)
    p.add_argument(
        "--out",
        required=True,
        metavar="CSV",
        help="output CSV (refuses to overwrite an existing file without --force)",
    )
    p.add_argument(
        "--report",
        default=None,
        metavar="JSON",
        help="also write a JSON summary (the numbers printed, the parameters, the "
        "package version and the command line)",
    )
    p.add_argument("--force", action="store_true", help="overwrite --out/--report if they exist")


def add_parser(sub):
    p = sub.add_parser(
        "simulate",
        help="simulate the stepping IDM and write its trajectory",
        description="Simulate the stepping IDM and write t,V,x1,v1,x2,v2,h,z.",
    )
    add_drive_options(p)
    _add_outputs(p)
    p.set_defaults(run=run_simulate)

    q = sub.add_parser(
        "simulate-fixed",
        help="simulate the fixed-body rig (eq. 6)",
        description="Simulate the fixed-body identification rig (eq. 6: main "
        "body screwed down) and write t,V,xp,vp,h.",
    )
    add_drive_options(q)
    _add_outputs(q)
    q.set_defaults(run=run_simulate_fixed)


def _save_times(args, waveform):
    import numpy as np

    T = float(waveform.period)
    total = float(waveform.duration(args.cycles))
    dt = args.dt_save if args.dt_save is not None else T / 100
    n = int(np.floor(total / dt + 1e-9))
    ts = np.arange(n + 1) * dt
    if total - ts[-1] > 1e-12:
        ts = np.append(ts, total)
    return ts


def _check(args):
    """Everything that needs no model: the numbers, the output paths."""
    from . import CLIError

    if args.cycles < 1:
        raise CLIError(f"--cycles must be a positive integer, got {args.cycles}")
    if args.dt_save is not None and not args.dt_save > 0:
        raise CLIError(f"--dt-save must be positive, got {args.dt_save}")
    inputs = [args.waveform_file] if args.waveform_file is not None else []
    check_distinct(out=args.out, report=args.report)
    out = check_out_path(args.out, args.force, inputs)
    report = (
        check_out_path(args.report, args.force, inputs, option="--report")
        if args.report is not None
        else None
    )
    return out, report


def _write_report(path, args, params, summary):
    if path is None:
        return
    rep = {
        **report_meta(args),
        **summary,
        "parameters": {k: float(v) for k, v in params.to_floats().items()},
        "overrides": list(args.set),
        "csv": str(args.out),
    }
    write_json(path, rep)


def run_simulate(args):
    out, report = _check(args)
    params = params_from_args(args)
    w = waveform_from_args(args)
    ts = _save_times(args, w)
    start_work(args)
    import numpy as np

    from .. import simulate

    tr = simulate(params, w, args.cycles, ts=ts)
    write_csv(out, tr.columns())
    x1, t = np.asarray(tr.x1), np.asarray(tr.t)
    net = float(x1[-1] - x1[0])
    print(f"net displacement: {net * 1e6:.6f} um over {args.cycles} cycles")
    print(
        f"mean step per cycle: {net / args.cycles * 1e6:.6f} um (over all {args.cycles} "
        f"cycles: the start-up transient from rest is included)"
    )
    summary = {
        "net_displacement_m": net,
        "cycles": args.cycles,
        "step_per_cycle_m": net / args.cycles,
        "samples": len(ts),
    }
    if args.cycles >= 2:  # the last period alone: the steady step, without the start-up
        T = float(w.duration(args.cycles)) / args.cycles
        last = float(np.interp(t[-1], t, x1) - np.interp(t[-1] - T, t, x1))
        print(f"last-cycle step: {last * 1e6:.6f} um (steady state, no start-up transient)")
        summary["last_cycle_step_m"] = last
    _write_report(report, args, params, summary)
    print(f"wrote {out} ({len(ts)} samples)" + (f" and {report}" if report else ""))
    return 0


def run_simulate_fixed(args):
    out, report = _check(args)
    params = params_from_args(args)
    w = waveform_from_args(args)
    ts = _save_times(args, w)
    start_work(args)
    import numpy as np

    from .. import simulate_fixed_body

    tr = simulate_fixed_body(params, w, args.cycles, ts=ts)
    write_csv(out, tr.columns())
    xp = np.asarray(tr.xp)
    print(f"peak x_p: {xp.max() * 1e6:.6f} um, final x_p: {xp[-1] * 1e6:.6f} um")
    _write_report(
        report,
        args,
        params,
        {
            "peak_xp_m": float(xp.max()),
            "final_xp_m": float(xp[-1]),
            "cycles": args.cycles,
            "samples": len(ts),
        },
    )
    print(f"wrote {out} ({len(ts)} samples)" + (f" and {report}" if report else ""))
    return 0
