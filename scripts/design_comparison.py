"""The waveform comparison the paper could not make (issue 4, items 4 and 5).

At the paper's settings (T = 3 ms, 100 V, V >= 0; hysteresis off — the feedforward
compensator removes it, see docs/design.md), forward and backward:

- the paper's ellipse and triangle (t_r = 0.5 ms);
- the ellipse (p = 2) and the triangle (p = 1), each optimised within its family
  (rise fraction t_r/T free, V_max = 100 V);
- the best superellipse (p and t_r/T free);
- the free-form optimum (16-harmonic Fourier series spanning 0..100 V, from the ellipse);
- robust design: the superellipse optimised for the mean velocity over a batch of
  friction parameters, against the nominal optimum, on fresh perturbed parameters.

Writes docs/design/comparison.json (every waveform's parameters, its step per cycle at
the default tolerance over 10 cycles after 2 start-up cycles, the objective history).
Run:  python scripts/design_comparison.py [--out docs/design/comparison.json] [--force]
(about 10 minutes on 2 cores; the notebook 03_waveform_design reads the result).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np

import idm_jax as I
from idm_jax import design as D, waveforms as W

CYCLES, SKIP = 12, 2  # final check: default tolerance


def row(label, family, direction, waveform, params, desc, history=None):
    r = D.step_per_cycle(params, waveform, CYCLES, SKIP)
    out = {
        "label": label,
        "family": family,
        "direction": direction,
        "waveform": desc,
        "step_per_cycle_um": r["step_per_cycle"] * 1e6,
        "mean_velocity_mm_s": r["mean_velocity"] * 1e3,
        "steps_um": [s * 1e6 for s in r["steps"]],
    }
    if history is not None:
        out["objective_history_mm_s"] = [h["objective"] * 1e3 for h in history]
    print(
        f"{direction:8s} {label:34s} {out['step_per_cycle_um']:+.4f} um/cycle "
        f"{out['mean_velocity_mm_s']:+.4f} mm/s",
        flush=True,
    )
    return out


def se_desc(w):
    return {
        "shape": "superellipse",
        "p": float(w.p),
        "t_r": float(w.t_r),
        "T": float(w.T),
        "V_max": float(w.V_max),
        "direction": w.direction,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("docs/design/comparison.json"))
    ap.add_argument("--force", action="store_true")
    ap.add_argument("--steps-se", type=int, default=30)
    ap.add_argument("--steps-ff", type=int, default=60)
    ap.add_argument("--robust-batch", type=int, default=6)
    ap.add_argument("--skip-robust", action="store_true")
    ap.add_argument(
        "--append-mirrored",
        action="store_true",
        help="only add the mirrored-superellipse rows to an existing --out",
    )
    args = ap.parse_args(argv)
    if args.append_mirrored:
        return append_mirrored(args)
    if args.out.exists() and not args.force:
        raise SystemExit(f"{args.out} exists: pass --force to overwrite")
    t0 = time.perf_counter()
    params = I.IDMParams(alpha=0.0, beta=0.0, gamma=0.0)
    cons = D.Constraints(v_limit=100.0, v_min=0.0, period=3e-3)
    rows = []
    for direction in ("forward", "backward"):
        for p, name in ((2.0, "ellipse"), (1.0, "triangle")):
            w = W.superellipse(p=p, direction=direction)
            rows.append(
                row(f"{name} (paper, t_r = 0.5 ms)", name, direction, w, params, se_desc(w))
            )
        for fixed, name in ((("p", "V_max"), "ellipse"), (("V_max",), "superellipse")):
            fam = D.SuperellipseFamily(
                constraints=cons, direction=direction, fixed=fixed, start=(2.0, 1 / 6, 100.0, 3e-3)
            )
            res = D.optimize(fam, params, steps=args.steps_se, learning_rate=0.05)
            rows.append(
                row(
                    f"{name} optimised ({'t_r' if 'p' in fixed else 'p, t_r'} free)",
                    name,
                    direction,
                    res.waveform,
                    params,
                    se_desc(res.waveform),
                    res.history,
                )
            )
        fam = D.SuperellipseFamily(
            constraints=cons,
            direction=direction,
            fixed=("p", "V_max"),
            start=(1.0, 1 / 6, 100.0, 3e-3),
        )
        res = D.optimize(fam, params, steps=args.steps_se, learning_rate=0.05)
        rows.append(
            row(
                "triangle optimised (t_r free)",
                "triangle",
                direction,
                res.waveform,
                params,
                se_desc(res.waveform),
                res.history,
            )
        )
        fam = D.FreeformFamily(constraints=cons, direction=direction, K=16, span=100.0)
        res = D.optimize(fam, params, steps=args.steps_ff, learning_rate=0.05)
        d = fam.describe(res.theta)
        d["shape"] = "fourier"
        rows.append(
            row(
                "free-form optimum (K = 16)",
                "freeform",
                direction,
                res.waveform,
                params,
                d,
                res.history,
            )
        )
        print(f"  ... {time.perf_counter() - t0:.0f} s", flush=True)

    out = {
        "settings": {
            "T": 3e-3,
            "V_limit": 100.0,
            "V_min": 0.0,
            "hysteresis": "off",
            "final_cycles": CYCLES,
            "skip": SKIP,
            "objective": "mean velocity over cycles 2..4 (FAST_SOLVER)",
        },
        "rows": rows,
        "robust": None,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")  # the rows first
    if not args.skip_robust:
        out["robust"] = robust_study(params, cons, args.robust_batch, args.steps_se)
    out["seconds"] = time.perf_counter() - t0
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out} ({out['seconds']:.0f} s)")


def append_mirrored(args):
    """Rows for the superellipse of the opposite orientation started at the map's best
    (p = 0.5, t_r/T = 0.45): a backward-oriented p < 1 drive steps forward, and vice versa."""
    data = json.loads(args.out.read_text())
    params = I.IDMParams(alpha=0.0, beta=0.0, gamma=0.0)
    cons = D.Constraints(v_limit=100.0, v_min=0.0, period=3e-3)
    data["rows"] = [r for r in data["rows"] if "mirrored" not in r["label"]]
    for direction in ("forward", "backward"):
        fam = D.SuperellipseFamily(
            constraints=cons,
            direction=direction,
            fixed=("V_max",),
            start=(0.5, 0.45, 100.0, 3e-3),
            mirrored=True,
        )
        w0 = fam.waveform(fam.init())
        data["rows"].append(
            row(
                "mirrored superellipse (map start)",
                "superellipse",
                direction,
                w0,
                params,
                se_desc(w0),
            )
        )
        res = D.optimize(fam, params, steps=args.steps_se, learning_rate=0.05)
        data["rows"].append(
            row(
                "mirrored superellipse optimised",
                "superellipse",
                direction,
                res.waveform,
                params,
                se_desc(res.waveform),
                res.history,
            )
        )
    args.out.write_text(json.dumps(data, indent=1) + "\n")
    print(f"updated {args.out}")


def robust_study(params, cons, n, steps):
    """Nominal vs robust superellipse (forward), on fresh perturbed parameters."""
    train = D.sample_params(params, n=n, seed=1)
    test = D.sample_params(params, n=16, seed=2)
    fam = D.SuperellipseFamily(
        constraints=cons, direction="forward", fixed=("V_max",), start=(2.0, 1 / 6, 100.0, 3e-3)
    )
    nominal = D.optimize(fam, params, steps=steps, learning_rate=0.05)
    rob = D.optimize(fam, train, steps=steps, learning_rate=0.05)

    def evaluate(w):
        v, ok = jax.vmap(lambda p: D.mean_velocity(p, w, 8, 2, I.TSIT5_SOLVER))(test)
        v = np.asarray(v)
        return {
            "mean_mm_s": float(v.mean() * 1e3),
            "min_mm_s": float(v.min() * 1e3),
            "std_mm_s": float(v.std() * 1e3),
            "all_ok": bool(np.all(ok)),
            "per_sample_mm_s": (v * 1e3).tolist(),
        }

    ell = W.ellipse()
    out = {
        "spread": D.ROBUST_SPREAD,
        "train_batch": n,
        "test_batch": 16,
        "nominal": {
            "waveform": se_desc(nominal.waveform),
            **evaluate(nominal.waveform),
            "nominal_mm_s": row(
                "nominal optimum",
                "superellipse",
                "forward",
                nominal.waveform,
                params,
                se_desc(nominal.waveform),
            )["mean_velocity_mm_s"],
        },
        "robust": {
            "waveform": se_desc(rob.waveform),
            **evaluate(rob.waveform),
            "nominal_mm_s": row(
                "robust optimum",
                "superellipse",
                "forward",
                rob.waveform,
                params,
                se_desc(rob.waveform),
            )["mean_velocity_mm_s"],
        },
        "ellipse": {"waveform": se_desc(ell), **evaluate(ell)},
    }
    for k in ("nominal", "robust", "ellipse"):
        print(
            f"robust study: {k:8s} on perturbed params: mean {out[k]['mean_mm_s']:.4f} "
            f"min {out[k]['min_mm_s']:.4f} mm/s",
            flush=True,
        )
    return out


if __name__ == "__main__":
    main()
