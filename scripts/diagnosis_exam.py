#!/usr/bin/env python
"""The diagnosis exam on cases idm_jax did not make (docs/diagnosis.md's exam table).

For every effect (and the controls: no effect) and every seed, tests/independent_effects.py
writes a case — the device drawn across the search ranges, its nuisance constants off
their assumed values, the effect written from its physics in a parameterisation of its
own, integrated by scipy under the DA converter's held 12-bit command, white + 1/f noise
and a slow sensor-offset drift — and `idm_jax.diagnose.diagnose` reads only the folder.
A row: truth, what was named, the verdict, the final RMS residual over the true noise
floor, the time. Scored strictly: a case with an effect is right when the effect is
named first and nothing else is named; a control when nothing is named and
``unmodelled`` is false.

    python scripts/diagnosis_exam.py OUT_DIR [--effects NAME ...] [--seeds 11 12 13]
        [--visibility 10] [--controls 3]
"""

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import independent_effects as X  # noqa: E402

from idm_jax.diagnose import diagnose  # noqa: E402
from idm_jax.io import read_case  # noqa: E402


def run_case(folder, effect, seed, visibility):
    truth = X.make(folder, effect, seed, visibility=visibility)
    t0 = time.perf_counter()
    d = diagnose(read_case(folder))
    dt = time.perf_counter() - t0
    rep = d.report()
    named = [e["effect"] for e in rep["detected"]]
    want = [] if effect is None else [effect]
    right = named == want and (effect is not None or not rep["unmodelled"])
    return {
        "truth": effect or "control",
        "seed": seed,
        "visibility": visibility,
        "strength": truth["strength"],
        "named": named,
        "unmodelled": rep["unmodelled"],
        "right": bool(right),
        "baseline_over_noise": rep["baseline"]["rmse"] / truth["noise"],
        "final_over_noise": rep["final"]["rmse"] / truth["noise"],
        "time_s": dt,
    }


def table(rows) -> str:
    out = [
        "| truth | seed | visibility | named | unmodelled | right | baseline / noise "
        "| final / noise | time |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['truth']} | {r['seed']} | {r['visibility']:g} | "
            f"{', '.join(r['named']) or '-'} | {r['unmodelled']} | "
            f"{'yes' if r['right'] else '**no**'} | {r['baseline_over_noise']:.2f} | "
            f"{r['final_over_noise']:.2f} | {r['time_s']:.0f} s |"
        )
    n = len(rows)
    k = sum(r["right"] for r in rows)
    out.append(f"\n{k} of {n} right.")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--effects", nargs="+", default=list(X.EFFECTS))
    ap.add_argument("--seeds", type=int, nargs="+", default=[11, 12, 13])
    ap.add_argument("--visibility", type=float, nargs="+", default=[10.0])
    ap.add_argument("--controls", type=int, default=3, help="control cases (no effect)")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    jobs = [(None, 1000 + k, 0.0) for k in range(a.controls)]
    jobs += [(e, s, v) for e in a.effects for s in a.seeds for v in a.visibility]
    rows = []
    for effect, seed, vis in jobs:
        name = f"{effect or 'control'}_{seed}_{vis:g}"
        row = run_case(a.out / name, effect, seed, vis)
        rows.append(row)
        print(json.dumps(row), flush=True)
        (a.out / "exam.json").write_text(json.dumps(rows, indent=2) + "\n")
    md = table(rows)
    (a.out / "exam.md").write_text(md + "\n")
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
