"""Profile: where a fit's Levenberg-Marquardt steps go, and what another solver saves.

    python benchmarks/profile_lm.py [--seeds 3]

The 3-parameter fixed-body rig problem of bench_fit.py (2 ellipse cycles at 20 kHz, 5 nm
noise, alpha, beta, gamma free from a start 20-50 % off), one recording per seed:

1. the rms residual at every LM linearisation (accepted or rejected step) of
   ``idm_jax.fit`` with its defaults (rtol = atol = 1e-8): the step at which the cost
   stops changing in 8 digits, against the step at which LM stops;
2. the same fit with ``solver=optimistix.Dogleg(rtol=1e-8, atol=1e-4)``: its steps, and
   how far its optimum lies from LM's in standard errors.
(benchmarks/RESULTS.md, "Fits".)
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from _common import I, machine

FREE = ("alpha", "beta", "gamma")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    a = ap.parse_args(argv)
    import importlib

    import optimistix as optx

    from idm_jax import synth

    F = importlib.import_module("idm_jax.fit")  # the module (idm_jax.fit is the function)

    truth = I.IDMParams(alpha=0.5, beta=0.01, gamma=0.002)
    start = I.FixedBody(I.IDMParams(alpha=0.4, beta=0.012, gamma=0.001))
    costs = []
    # the progress hook fires once per linearisation with the mean squared residual
    F._BAR.tick = lambda c: costs.append(math.sqrt(max(c, 0.0)) * F.RESIDUAL_SCALE)
    print(f"# profile_lm on {machine()}\n")
    for seed in range(a.seeds):
        rec = synth.measure(
            I.FixedBody(truth),
            I.waveforms.ellipse(),
            2,
            fs=20e3,
            noise=5e-9,
            experiment="fixed_body",
            seed=seed,
            name=f"r{seed}.csv",
        )
        costs.clear()
        lm = F.fit(start, [rec], FREE)
        trace = np.array(costs)
        settled = int(np.argmax(np.abs(trace - trace[-1]) <= 1e-8 * trace[-1])) + 1
        dl = F.fit(start, [rec], FREE, solver=optx.Dogleg(rtol=1e-8, atol=1e-4))
        diff = max(abs(dl.values[n] - lm.values[n]) / lm.stderr[n] for n in FREE)
        print(
            f"seed {seed}: LM {lm.n_iter} steps, rms residual settled (8 digits) at "
            f"linearisation {settled} of {trace.size}; Dogleg {dl.n_iter} steps, "
            f"{diff:.1e} standard errors from LM's optimum"
        )
        print("  rms residual per linearisation [nm]: " + " ".join(f"{c * 1e9:.4f}" for c in trace))


if __name__ == "__main__":
    main()
