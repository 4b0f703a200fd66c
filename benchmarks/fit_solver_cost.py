"""Which ODE solver should the fits use? One `fit` of the same problem with diffrax's
Tsit5 at 1e-8 (`FIT_SOLVER`) and with the default simulator's unrolled Dopri8 at 1e-6:
the first fit (trace, compile, run) and a second fit of the same structure from other
start values (compiled programs reused).

The problem: mu_s, mu_k and sigma1 from two 4-cycle stepping records at 50 kHz (an
ellipse forward, a triangle backward; 2 nm sensor noise). Each solver runs in its own
process, so that neither reuses the other's compiled programs.

    python benchmarks/fit_solver_cost.py
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import time

import diffrax
from _common import I, W, machine, table

SOLVERS = {
    "diffrax Tsit5, 1e-8, I (FIT_SOLVER)": None,
    "Dopri8 unrolled, 1e-6, PI (SolverConfig())": "default",
}


def one(which: str) -> dict:
    from idm_jax import synth
    from idm_jax.fit import FIT_SOLVER, fit

    cfg = (
        FIT_SOLVER
        if which is None or which == "None"
        else dataclasses.replace(I.SolverConfig(), adjoint=diffrax.ForwardMode())
    )
    truth = I.IDMParams(mu_s=0.5, mu_k=0.4)
    recs = [
        synth.measure(truth, W.ellipse(), 4, fs=50e3, seed=1, name="a.csv"),
        synth.measure(truth, W.triangle("backward"), 4, fs=50e3, seed=2, name="b.csv"),
    ]
    free = ["mu_s", "mu_k", "sigma1"]
    t0 = time.perf_counter()
    r1 = fit(I.IDMParams(), recs, free, config=cfg)
    t1 = time.perf_counter()
    fit(I.IDMParams(mu_s=0.52, mu_k=0.38), recs, free, config=cfg)
    t2 = time.perf_counter()
    return {"first_s": t1 - t0, "second_s": t2 - t1, "mu_k": float(r1.values["mu_k"])}


def main(argv=None):
    if argv is None:
        argv = sys.argv[1:]
    if argv[:1] == ["--only"]:
        print(json.dumps(one(argv[1])))
        return 0
    rows = []
    for name, which in SOLVERS.items():
        r = subprocess.run(
            [sys.executable, __file__, "--only", str(which)],
            capture_output=True,
            text=True,
            check=True,
        )
        res = json.loads(r.stdout.strip().splitlines()[-1])
        rows.append([name, f"{res['first_s']:.1f}", f"{res['second_s']:.1f}", f"{res['mu_k']:.5f}"])
        print(rows[-1], flush=True)
    print(f"\n{machine()}\n")
    print(table(rows, ["ODE solver", "first fit [s]", "second fit [s]", "fitted mu_k (truth 0.4)"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
