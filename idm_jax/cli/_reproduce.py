"""``idm reproduce``: the paper's Section 6 (Figs. 8 and 9) and the reproduction table."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ._common import report_meta, start_work


def add_parser(sub):
    p = sub.add_parser(
        "reproduce",
        help="reproduce the paper's Section 6: Figs. 8a-d, 9a-d, reproduction.json/.md",
        description=(
            "Simulate the paper's Section 6 with the model: Figs. 8a-d (voltage, x1 with "
            "and without hysteresis, force-voltage loop, friction force) and 9a-d (ellipse vs "
            "triangle, forward and backward) as PNGs, DIR/reproduction.json and "
            "DIR/reproduction.md (each claim of the paper confirmed or refuted, the model's "
            "defect 3: the literal Bouc-Wen values and the ones that give the 9.4 % loss). "
            "Takes one to two minutes; progress goes to stderr."
        ),
    )
    p.add_argument("--out", required=True, type=Path, metavar="DIR", help="output directory")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs in DIR")
    p.add_argument(
        "--cycles",
        type=int,
        default=10,
        metavar="N",
        help="drive periods per simulation (>= 4, default 10)",
    )
    p.add_argument(
        "--target-loss",
        type=float,
        default=9.4,
        metavar="PERCENT",
        help="displacement loss the chosen Bouc-Wen values must give (default: the paper's 9.4)",
    )
    p.add_argument(
        "--no-compensator",
        action="store_true",
        help="skip idm_jax.compensator's entry (Fig. 10) even if it is installed",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(run=run_reproduce)


def run_reproduce(args):
    from . import CLIError

    if args.cycles < 4:
        raise CLIError(
            f"--cycles must be >= 4 (two start-up cycles, then a steady state), got {args.cycles}"
        )
    if not 0 < args.target_loss < 100:
        raise CLIError(f"--target-loss must be between 0 and 100 percent, got {args.target_loss}")
    if args.out.exists() and not args.out.is_dir():
        raise CLIError(f"--out {args.out} is a file, not a directory")
    from ..reproduce import existing_outputs, write_reproduction

    clash = existing_outputs(args.out)
    if clash and not args.force:
        raise CLIError(
            f"{args.out} already holds {', '.join(p.name for p in clash[:3])}"
            f"{' ...' if len(clash) > 3 else ''}: refusing to overwrite (pass "
            f"--force or choose another directory)"
        )
    t0 = time.perf_counter()

    def progress(line):
        if not args.quiet:
            print(f"[{time.perf_counter() - t0:5.1f} s] {line}", file=sys.stderr, flush=True)

    start_work(args)
    rep = write_reproduction(
        args.out,
        force=args.force,
        cycles=args.cycles,
        target_loss=args.target_loss,
        compensator=not args.no_compensator,
        progress=progress,
        meta=report_meta(args),
    )
    progress("done")
    s = rep.summary
    st, s0 = s["step_per_cycle_um"], s["step_per_cycle_um_no_hysteresis"]
    print("step per cycle [um]     no hysteresis   with hysteresis (chosen)")
    for k in st:
        print(f"  {k:<20} {s0[k]:+14.4f} {st[k]:+14.4f}")
    ch, lit = s["chosen"], s["literal"]
    print(
        f"hysteresis displacement loss: {s['hysteresis_displacement_loss_percent']:.3f} % "
        f"(paper 9.4 %) with alpha={ch['alpha']:.4g}, beta={ch['beta']:.3g}, "
        f"gamma={ch['gamma']:.3g} (= {ch['scale_of_literal']:.4g} x the paper's values)"
    )
    print(
        f"literal alpha=10, beta=0.06, gamma=-0.06: "
        f"{lit['step_per_cycle_um']['ellipse_forward']:+.3f} um/cycle forward ellipse "
        f"(k_p h up to {lit['max_kp_h_over_max_Fp']:.1f} x F_p)"
    )
    if "compensated_displacement_loss_percent" in s:
        print(
            f"compensated displacement loss: "
            f"{s['compensated_displacement_loss_percent']:.3f} % (paper 0.15 %)"
        )
    for c in s["claims"]:
        print(f"  [{'confirmed' if c['confirmed'] else 'refuted'}] {c['claim']}")
    print(f"wrote {args.out}/reproduction.json, reproduction.md and the figures")
    return 0
