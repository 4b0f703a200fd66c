#!/usr/bin/env python
"""The detection table of idm diagnose on concealed cases (docs/diagnosis.md).

    python scripts/detection_table.py OUT_DIR [--size full|short] [--seed N] [--pairs]
                                      [--cases a,b] [--jobs J]

Generates the suite of idm_jax.synth_cases (control, every effect of the vocabulary,
an out-of-library drag, optionally pairs) under OUT_DIR, diagnoses every case blind
(the diagnosis reads only the case folder; the truth is compared afterwards), and
writes OUT_DIR/detection_table.md and OUT_DIR/detection_table.json. --jobs runs cases
in parallel processes (each JAX process is mostly single-threaded).
"""

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path


def diagnose_one(case_dir: Path):
    from idm_jax import io
    from idm_jax.diagnose import diagnose

    t0 = time.perf_counter()
    d = diagnose(io.read_case(case_dir))
    rep = d.report()
    rep["_time_s"] = time.perf_counter() - t0
    rep["_noise_estimate"] = d.noise
    (case_dir.parent / f"{case_dir.name}.report.json").write_text(json.dumps(rep, indent=2))
    return rep


def row(name, truth, rep):
    true = [e["effect"] for e in truth["effects"]]
    det = [e["effect"] for e in rep["detected"]]
    floor = truth["noise_floor"]
    if name == "control":
        ok = not det and not rep["unmodelled"]
    elif name == "out_of_library":
        ok = not det and rep["unmodelled"]
    else:
        ok = bool(det) and det[0] in true and set(det) <= set(true) and not rep["unmodelled"]
    return {
        "case": name,
        "concealed": true,
        "detected": det,
        "unmodelled": rep["unmodelled"],
        "correct": ok,
        "baseline_rmse_nm": rep["baseline"]["rmse"] * 1e9,
        "final_rmse_nm": rep["final"]["rmse"] * 1e9,
        "noise_floor_nm": floor * 1e9,
        "final_over_floor": rep["final"]["rmse"] / floor,
        "params": {e["effect"]: e["params"] for e in rep["detected"]},
        "true_params": {e["effect"]: e["params"] for e in truth["effects"]},
        "time_s": rep["_time_s"],
    }


def markdown(rows, size):
    out = [
        "| case | concealed | detected | unmodelled | baseline RMSE [nm] | final RMSE [nm] "
        "| noise floor [nm] | final / floor | correct | time [s] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['case']} | {', '.join(r['concealed']) or '-'} | "
            f"{', '.join(r['detected']) or '-'} | {r['unmodelled']} | "
            f"{r['baseline_rmse_nm']:.1f} | {r['final_rmse_nm']:.2f} | "
            f"{r['noise_floor_nm']:.2f} | {r['final_over_floor']:.2f} | "
            f"{'yes' if r['correct'] else '**no**'} | {r['time_s']:.0f} |"
        )
    n_ok = sum(r["correct"] for r in rows)
    out.append("")
    out.append(f"{n_ok} of {len(rows)} cases correct (size {size}).")
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("out", type=Path)
    ap.add_argument("--size", choices=["full", "short"], default="full")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pairs", action="store_true")
    ap.add_argument("--cases", default=None)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--one", type=Path, default=None, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.one is not None:  # worker
        diagnose_one(a.one)
        return
    from idm_jax.synth_cases import make_suite

    cases = a.cases.split(",") if a.cases else None
    truth_file = a.out / "truth.json"
    if truth_file.exists():
        truth = json.loads(truth_file.read_text())
        if cases:
            truth = {k: v for k, v in truth.items() if k in cases}
    else:
        truth = make_suite(a.out, size=a.size, seed=a.seed, pairs=a.pairs, cases=cases)
    todo = [n for n in truth if not (a.out / f"{n}.report.json").exists()]
    procs = []
    for name in todo:
        while len([p for p in procs if p.poll() is None]) >= a.jobs:
            time.sleep(2)
        print(f"diagnosing {name} ...", flush=True)
        procs.append(
            subprocess.Popen(
                [sys.executable, __file__, str(a.out), "--one", str(a.out / name)],
                env=dict(os.environ),
            )
        )
    for p in procs:
        p.wait()
    rows = []
    for name in truth:
        f = a.out / f"{name}.report.json"
        if f.exists():
            rows.append(row(name, truth[name], json.loads(f.read_text())))
    md = markdown(rows, truth[next(iter(truth))]["size"] if truth else a.size)
    (a.out / "detection_table.md").write_text(md + "\n")
    (a.out / "detection_table.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(md)


if __name__ == "__main__":
    main()
