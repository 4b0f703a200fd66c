#!/usr/bin/env python
"""Blind runs on physics outside the library, at full size (docs/learned-term.md).

For each out-of-library effect of idm_jax.neural.UNMODELLED (quadratic drag, d33 drift,
backlash in the weight's mount): write a case (the truth kept apart), run the diagnosis
blind with the learned term (`diagnose(case, learn=True)`), and print whether it says
`unmodelled: true`, the dependence the description names against the truth, and the
held-out RMSE against the noise floor. Usage:

    python scripts/unmodelled_table.py OUT_DIR [--size full|short] [--seed 0]
        [--no-diagnose]   # skip the library diagnosis: close_gap only (much faster)
"""

import argparse
import json
import sys
import time
from pathlib import Path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--size", default="full", choices=("full", "short"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-diagnose", action="store_true")
    args = ap.parse_args(argv)
    from idm_jax import IDM, IDMParams, io, neural
    from idm_jax.diagnose import diagnose

    rows = []
    for i, eff in enumerate(neural.UNMODELLED):
        folder = args.out / eff
        truth = neural.make_unmodelled_case(
            folder, eff, size=args.size, seed=args.seed * 100 + i, overwrite=True
        )
        case = io.read_case(folder)
        t0 = time.perf_counter()
        if args.no_diagnose:
            L = neural.report_section(neural.close_gap(case, IDM(IDMParams(alpha=0.3))))
            unmodelled = None
        else:
            rep = diagnose(case, learn=True).report()
            unmodelled, L = rep["unmodelled"], rep.get("learned", {})
        row = {
            "effect": eff,
            "truth": truth["params"],
            "unmodelled": unmodelled,
            "dependence_true": truth["dependence"],
            "dependence": L.get("dependence"),
            "placement": L.get("placement"),
            "expression": L.get("expression"),
            "baseline_heldout_nm": 1e9 * (L.get("baseline_rmse_heldout") or float("nan")),
            "learned_heldout_nm": 1e9 * (L.get("rmse_heldout") or float("nan")),
            "noise_floor_nm": 1e9 * truth["noise_floor"],
            "time_s": time.perf_counter() - t0,
        }
        row["ratio"] = row["learned_heldout_nm"] / row["noise_floor_nm"]
        rows.append(row)
        print(json.dumps(row), flush=True)
    (args.out / "table.json").write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
