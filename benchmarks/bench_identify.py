"""Time of `idm_jax.identify` on a full-size case, stage by stage, cold and warm.

The case: tests/independent.py's full plan (five recordings, 15 cycles at 100 kHz,
16 500 samples; scipy-integrated, zero-order-hold command, white + 1/f noise), device
seed 1. "cold" is the first call in a fresh process (every program compiled); "warm"
a second call on another noise draw of the same device (the compiled programs reused:
what a second `idm identify` of the same shape costs with JAX's persistent cache).

    python benchmarks/bench_identify.py [--out DIR] [--seed 1]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import independent  # noqa: E402

import idm_jax as I  # noqa: E402
from idm_jax.io import read_case  # noqa: E402


def yardstick() -> float:
    """Seconds of a fixed numpy workload (five SVDs of a 3000 x 200 matrix): the speed
    of the machine on the day, so that runs of other days compare."""
    A = np.random.default_rng(0).standard_normal((3000, 200))
    t0 = time.perf_counter()
    for _ in range(5):
        np.linalg.svd(A, full_matrices=False)
    return time.perf_counter() - t0


def _run(folder):
    case = read_case(folder)
    t0 = time.perf_counter()
    res = I.identify(case.recordings, known=case.parameters)
    return res, time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    out = a.out or Path(tempfile.mkdtemp(prefix="bench_identify_"))
    truth = independent.make(out / "case", a.seed, noise_seeds=[a.seed * 100 + 1])
    n = sum(len(read_case(out / "case").recordings[i].t) for i in range(5))
    print(
        f"machine: {platform.processor() or platform.machine()}, "
        f"{__import__('os').cpu_count()} cores, yardstick {yardstick():.2f} s; case: 5 "
        f"recordings, {n} samples"
    )
    rows = {}
    for label, folder in (("cold", out / "case"), ("warm", out / "case" / "noise_0")):
        res, dt = _run(folder)
        rows[label] = {
            "total_s": dt,
            "success": res.success,
            "stages": {s.name: s.time_s for s in res.stages},
        }
        worst = max(res.fit.rmse.values()) / truth["noise"]
        stages = ", ".join(f"{s.name} {s.time_s:.1f} s" for s in res.stages)
        print(
            f"{label}: {dt:6.1f} s  ({stages}); success {res.success}, worst RMSE "
            f"{worst:.3f} x the noise floor"
        )
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
