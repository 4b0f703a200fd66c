#!/usr/bin/env python
"""close_gap on short out-of-library cases at chosen seeds (docs/learned-term.md).

Each EFFECT:SEED writes the short case `make_unmodelled_case(..., seed=SEED)` (the
strength and the device are drawn from the seed), runs `close_gap` from the default
values (alpha = 0.3) and prints one JSON line: the truth, the placement chosen, the
dependence named, the held-out RMSE against the noise floor, the score test and every
candidate fitted. Usage:

    python scripts/unmodelled_seeds.py OUT_DIR mount_backlash:2 d33_drift:3
        [--top 4] [--steps 24] [--size short|full] [--no-library] [--progress]

`--table ROWS.jsonl` prints the markdown table of docs/learned-term.md from the
JSON lines of earlier runs (no fitting). `--size full`: the full plan (training forward
100 V, backward 100 V, forward 70 V at 500 Hz, 8 cycles at 50 kHz; held out forward
85 V), ~10 min per case on 2 cores.
"""

import argparse
import json
import sys
import time
from pathlib import Path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, nargs="?")
    ap.add_argument("cases", nargs="*", help="EFFECT:SEED")
    ap.add_argument(
        "--table",
        type=Path,
        default=None,
        help="print the markdown table of these JSON lines and exit",
    )
    ap.add_argument("--top", type=int, default=None)
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--size", default="short", choices=("short", "full"))
    ap.add_argument(
        "--no-library",
        action="store_true",
        help="skip the physics-library scan (close_gap(library=False))",
    )
    ap.add_argument("--progress", action="store_true")
    args = ap.parse_args(argv)
    if args.table is not None:
        print(table([json.loads(ln) for ln in args.table.read_text().splitlines() if ln.strip()]))
        return 0
    if args.out is None or not args.cases:
        ap.error("give OUT_DIR and at least one EFFECT:SEED (or --table ROWS.jsonl)")
    from idm_jax import IDM, IDMParams, io, neural

    kw = {k: v for k, v in (("top", args.top), ("steps", args.steps)) if v is not None}
    if args.no_library:
        kw["library"] = False
    for spec in args.cases:
        eff, seed = spec.split(":")
        folder = args.out / f"{eff}_{seed}"
        truth = neural.make_unmodelled_case(
            folder, eff, seed=int(seed), size=args.size, overwrite=True
        )
        t0 = time.perf_counter()
        L = neural.report_section(
            neural.close_gap(
                io.read_case(folder), IDM(IDMParams(alpha=0.3)), progress=args.progress, **kw
            )
        )
        nf = truth["noise_floor"]
        nm = lambda x: None if x is None else round(1e9 * x, 3)  # noqa: E731
        row = {
            "effect": eff,
            "seed": int(seed),
            "size": args.size,
            "truth": truth["params"],
            "dependence_true": truth["dependence"],
            "dependence": L["dependence"],
            "placement": L["placement"],
            "model": L["model"],
            "inputs": L["inputs"],
            "expression": L["expression"],
            "baseline_heldout_nm": nm(L["baseline_rmse_heldout"]),
            "learned_train_nm": nm(L["rmse_train"]),
            "learned_heldout_nm": nm(L["rmse_heldout"]),
            "noise_floor_nm": nm(nf),
            "ratio": None if L["rmse_heldout"] is None else round(L["rmse_heldout"] / nf, 3),
            "pass": (
                L["dependence"] == truth["dependence"]
                and L["rmse_heldout"] is not None
                and L["rmse_heldout"] <= 1.5 * nf
            ),
            "scores": {k: round(v, 1) for k, v in L["scores"].items()},
            "candidates": {
                p: {"train_nm": nm(c["rmse_train"]), "heldout_nm": nm(c["rmse_heldout"])}
                for p, c in L["candidates"].items()
            },
            "symbolic": {
                p: {
                    "expression": c["expression"],
                    "train_nm": nm(c["rmse_train"]),
                    "heldout_nm": nm(c["rmse_heldout"]),
                }
                for p, c in L["symbolic"].items()
            },
            "library_scores": {k: round(v, 1) for k, v in L["library_scores"].items()},
            "time_s": round(time.perf_counter() - t0, 1),
            **kw,
        }
        print(json.dumps(row), flush=True)
    return 0


def _strength(row):
    ((k, v),) = row["truth"].items()
    unit = {"c_d": "", "b": " nm", "kappa": " /s"}.get(k, "")
    val = v * 1e9 if k == "b" else v
    return f"{row['seed']}: {k} = {val:.3g}{unit}"


def table(rows) -> str:
    """The markdown table of close_gap runs (one JSON line each)."""
    out = [
        "| concealed | seed: strength | chosen: placement, model | dependence named "
        "(formula) | held-out RMSE: paper's model -> learned | noise floor | ratio | right? |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        expr = r["expression"].replace("|", "\\|")
        model = "formula" if r["model"] == "symbolic" else "MLP"
        out.append(
            f"| {r['effect']} | {_strength(r)} | {r['placement']}, {model} | "
            f"{r['dependence']} (`{expr}`) | {r['baseline_heldout_nm']:.2f} -> "
            f"{r['learned_heldout_nm']:.2f} nm | {r['noise_floor_nm']:.2f} nm | "
            f"**{r['ratio']:.2f}x** | {'yes' if r['pass'] else 'NO'} |"
        )
    return "\n".join(out)


if __name__ == "__main__":
    sys.exit(main())
