"""``idm simulate`` and ``idm simulate-fixed``."""

from __future__ import annotations

import numpy as np

from ._common import (
    add_drive_options,
    add_set_option,
    check_out_path,
    params_from_args,
    waveform_from_args,
    write_csv,
)


def add_parser(sub):
    p = sub.add_parser("simulate", help="simulate the stepping IDM and write its trajectory",
                       description="Simulate the stepping IDM (MODEL.md) and write t,V,x1,v1,x2,v2,h,z.")
    add_drive_options(p)
    p.add_argument("--dt-save", type=float, default=None, metavar="DT",
                   help="sample spacing of the output [s] (default: period/100)")
    add_set_option(p)
    p.add_argument("--out", required=True, help="output CSV")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    p.set_defaults(run=run_simulate)

    q = sub.add_parser("simulate-fixed", help="simulate the fixed-body rig (eq. 6)",
                       description="Simulate the fixed-body identification rig and write t,V,xp,vp,h.")
    add_drive_options(q)
    q.add_argument("--dt-save", type=float, default=None, metavar="DT")
    add_set_option(q)
    q.add_argument("--out", required=True)
    q.add_argument("--force", action="store_true")
    q.set_defaults(run=run_simulate_fixed)


def _save_times(args, waveform):
    T = float(waveform.period)
    total = float(waveform.duration(args.cycles))
    dt = args.dt_save if args.dt_save is not None else T / 100
    if dt <= 0:
        raise ValueError(f"--dt-save must be positive, got {dt}")
    n = int(np.floor(total / dt + 1e-9))
    ts = np.arange(n + 1) * dt
    if total - ts[-1] > 1e-12:
        ts = np.append(ts, total)
    return ts


def _check_cycles(args):
    if args.cycles < 1:
        raise ValueError(f"--cycles must be a positive integer, got {args.cycles}")


def run_simulate(args):
    from .. import simulate

    _check_cycles(args)
    out = check_out_path(args.out, args.force)
    params = params_from_args(args)
    w = waveform_from_args(args)
    ts = _save_times(args, w)
    tr = simulate(params, w, args.cycles, ts=ts)
    write_csv(out, tr.columns())
    x1 = np.asarray(tr.x1)
    net = x1[-1] - x1[0]
    print(f"net displacement: {net * 1e6:.6f} um over {args.cycles} cycles")
    print(f"mean step per cycle: {net / args.cycles * 1e6:.6f} um")
    print(f"wrote {out} ({len(ts)} samples)")
    return 0


def run_simulate_fixed(args):
    from .. import simulate_fixed_body

    _check_cycles(args)
    out = check_out_path(args.out, args.force)
    params = params_from_args(args)
    w = waveform_from_args(args)
    ts = _save_times(args, w)
    tr = simulate_fixed_body(params, w, args.cycles, ts=ts)
    write_csv(out, tr.columns())
    xp = np.asarray(tr.xp)
    print(f"peak x_p: {xp.max() * 1e6:.6f} um, final x_p: {xp[-1] * 1e6:.6f} um")
    print(f"wrote {out} ({len(ts)} samples)")
    return 0
