#!/usr/bin/env python
"""Identification on recordings idm_jax did not make: the table of docs/identification.md.

For each seed, tests/independent.py draws a device across the search ranges (nuisance
constants sigma1, v_s, c_p up to +-20 % off their assumed values), simulates the full
five-recording plan (15 cycles at 100 kHz, 16 500 samples) with scipy, a zero-order-hold
12-bit command and white + 1/f sensor noise, and `idm_jax.identify` fits it with no start
values. A row: worst RMS residual / true noise floor, worst |error| / standard error over
the parameters the report calls determined, success, time. With ``--noise-draws K`` the
first device is measured again with K other noise draws, and the standard errors are
compared with the spread of the estimates.

    python scripts/identify_table.py OUT_DIR [--seeds 101 102 ...] [--noise-draws 5]
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import independent  # noqa: E402

import idm_jax as I  # noqa: E402
from idm_jax.io import read_case  # noqa: E402


def _identify(folder):
    case = read_case(folder)
    t0 = time.perf_counter()
    res = I.identify(case.recordings, known=case.parameters)
    return res, time.perf_counter() - t0


def _row(seed, truth, res, dt):
    floor = truth["noise"]
    worst_rmse = max(res.fit.rmse.values()) / floor
    z = {
        n: (res.values[n] - truth["device"][n]) / res.stderr[n]
        for n in res.determined
        if n in truth["device"]
    }
    worst = max(z, key=lambda n: abs(z[n])) if z else None
    return {
        "seed": seed,
        "rmse_over_floor": worst_rmse,
        "success": res.success,
        "determined": res.determined,
        "worst_z": (worst, z[worst]) if worst else None,
        "z": z,
        "time_s": dt,
        "stages_s": {s.name: round(s.time_s, 1) for s in res.stages},
        "drive": res.drive,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(101, 109)))
    ap.add_argument("--noise-draws", type=int, default=0)
    args = ap.parse_args(argv)
    rows = []
    for seed in args.seeds:
        folder = args.out / f"seed{seed}"
        draws = list(range(1, args.noise_draws + 1)) if seed == args.seeds[0] else []
        truth = independent.make(folder, seed, noise_seeds=[seed * 100 + k for k in draws])
        res, dt = _identify(folder)
        row = _row(seed, truth, res, dt)
        rows.append(row)
        print(json.dumps(row), flush=True)
        if draws:
            est = [[res.values[n] for n in res.fit.names]]
            for k in range(len(draws)):
                r2, dt2 = _identify(folder / f"noise_{k}")
                est.append([r2.values[n] for n in res.fit.names])
                print(json.dumps({"draw": k, **_row(seed, truth, r2, dt2)}), flush=True)
            spread = np.std(np.asarray(est), axis=0, ddof=1)
            ratio = {n: float(res.stderr[n] / s) for n, s in zip(res.fit.names, spread)}
            print(
                json.dumps({"seed": seed, "stderr_over_spread": ratio, "draws": len(est)}),
                flush=True,
            )
    print(
        "\n| seed | worst RMSE / noise floor | worst error / stderr (determined) | "
        "success | drive | time |\n|---|---|---|---|---|---|"
    )
    for r in rows:
        wz = f"{r['worst_z'][1]:+.2f} ({r['worst_z'][0]})" if r["worst_z"] else "-"
        print(
            f"| {r['seed']} | {r['rmse_over_floor']:.3f} | {wz} | {r['success']} | "
            f"{r['drive']} | {r['time_s']:.0f} s |"
        )


if __name__ == "__main__":
    main()
