#!/usr/bin/env python
"""The diagnosis exam on cases idm_jax did not make (docs/diagnosis.md's exam table).

For every effect (and the controls: no effect) and every seed, tests/independent_effects.py
writes a case — the device drawn across the search ranges, its nuisance constants off
their assumed values, the effect written from its physics in a parameterisation of its
own, integrated by scipy under the DA converter's held 12-bit command, white + 1/f noise
and a slow sensor-offset drift — and `idm_jax.diagnose.diagnose` reads only the folder.
A row: truth, what was named, the verdict, the final RMS residual over the true noise
floor, the time. Scored strictly: a case with an effect is right when the effect is
named and nothing else is; a pair when both are named and nothing else; a control when
nothing is named and ``unmodelled`` is false.

    python scripts/diagnosis_exam.py OUT_DIR [--effects NAME ...] [--seeds 11 12 13]
        [--visibility 10] [--controls 3] [--pairs A+B ...] [--full]

The small plan (default): three recordings (forward and backward ellipse stepping,
fixed-body ellipse) of 2-3 cycles at 50 kHz.
"""

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import independent as I0  # noqa: E402
import independent_effects as X  # noqa: E402

from idm_jax.diagnose import diagnose  # noqa: E402
from idm_jax.io import read_case  # noqa: E402


def run_case(folder, effect, seed, visibility, full=False, sensor_offset="auto"):
    size = {"plan": I0.PLAN_FULL, "fs": 100e3} if full else {}
    truth = X.make(folder, effect, seed, visibility=visibility, **size)
    t0 = time.perf_counter()
    d = diagnose(read_case(folder), sensor_offset=sensor_offset)
    dt = time.perf_counter() - t0
    rep = d.report()
    named = [e["effect"] for e in rep["detected"]]
    if effect is None:  # a control: nothing named, nothing unmodelled
        right = not named and not rep["unmodelled"]
    elif isinstance(effect, str):  # the effect named (first and alone)
        right = named == [effect]
    else:  # a pair: both named, nothing else
        right = sorted(named) == sorted(effect)
    return {
        "truth": "control"
        if effect is None
        else "+".join([effect] if isinstance(effect, str) else effect),
        "seed": seed,
        "visibility": visibility,
        "strength": truth["strength"],
        "named": named,
        # effects the records could not tell from a named one (the report's alternatives)
        "alternatives": sorted({a["effect"] for e in rep["detected"] for a in e["alternatives"]}),
        "unmodelled": rep["unmodelled"],
        "right": bool(right),
        "baseline_over_noise": rep["baseline"]["rmse"] / truth["noise"],
        "final_over_noise": rep["final"]["rmse"] / truth["noise"],
        "time_s": dt,
    }


def table(rows) -> str:
    out = [
        "| truth | seed | visibility | named | as good | unmodelled | right "
        "| baseline / noise | final / noise | time |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['truth']} | {r['seed']} | {r['visibility']:g} | "
            f"{', '.join(r['named']) or '-'} | {', '.join(r.get('alternatives', [])) or '-'} | "
            f"{r['unmodelled']} | "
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
    ap.add_argument("--effects", nargs="*", default=list(X.EFFECTS))
    ap.add_argument("--seeds", type=int, nargs="+", default=[11, 12, 13])
    ap.add_argument("--visibility", type=float, nargs="+", default=[10.0])
    ap.add_argument("--controls", type=int, default=3, help="control cases (no effect)")
    ap.add_argument(
        "--sensor-offset",
        default="auto",
        choices=("auto", "drift", "constant", "none"),
        help="the diagnosis's sensor_offset (default auto: drift on the rig, offset in "
        "stepping runs)",
    )
    ap.add_argument(
        "--full",
        action="store_true",
        help="the full plan (five recordings, 15 cycles at 100 kHz) instead of the small one",
    )
    ap.add_argument(
        "--pairs",
        nargs="*",
        default=[],
        help="pairs of effects concealed together (A+B), one case per seed",
    )
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    jobs = [(None, 1000 + k, 0.0) for k in range(a.controls)]
    jobs += [(e, s, v) for e in a.effects for s in a.seeds for v in a.visibility]
    jobs += [(tuple(p.split("+")), s, v) for p in a.pairs for s in a.seeds for v in a.visibility]
    rows = []
    for effect, seed, vis in jobs:
        label = "+".join(effect) if isinstance(effect, tuple) else effect or "control"
        name = f"{label}_{seed}_{vis:g}"
        row = run_case(a.out / name, effect, seed, vis, full=a.full, sensor_offset=a.sensor_offset)
        rows.append(row)
        print(json.dumps(row), flush=True)
        (a.out / "exam.json").write_text(json.dumps(rows, indent=2) + "\n")
    md = table(rows)
    (a.out / "exam.md").write_text(md + "\n")
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
