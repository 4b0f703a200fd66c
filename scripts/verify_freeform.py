"""Check the free-form optimum of docs/design/comparison.json against an independent
integration (scipy DOP853 at rtol 1e-11 on tests/reference.py's numpy right-hand side).

    python scripts/verify_freeform.py [--cycles 4]

Prints x1 at each period boundary from both integrations and their difference.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from reference import DEFAULTS, rhs_stepping  # noqa: E402

import idm_jax as I  # noqa: E402
from idm_jax import design as D  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", type=Path, default=ROOT / "docs/design/comparison.json")
    ap.add_argument("--cycles", type=int, default=4)
    ap.add_argument("--direction", default="forward")
    args = ap.parse_args(argv)
    rows = json.loads(args.json.read_text())["rows"]
    d = next(r for r in rows if r["family"] == "freeform" and r["direction"] == args.direction)[
        "waveform"
    ]
    w = I.Fourier(d["a0"], d["a"], d["b"], d["T"])
    T = d["T"]
    P = {**DEFAULTS, "alpha": 0.0, "beta": 0.0, "gamma": 0.0}
    scale = np.array([1e-6, 1e-3, 1e-6, 1e-3, 1e-6, 1e-6])
    k = np.arange(1, len(d["a"]) + 1)
    om = 2 * np.pi * k / T
    a, b = np.asarray(d["a"]), np.asarray(d["b"])

    def f(t, u):
        ph = om * t
        V = d["a0"] + np.sum(a * np.cos(ph) + b * np.sin(ph))
        dV = np.sum(om * (-a * np.sin(ph) + b * np.cos(ph)))
        return rhs_stepping(u * scale, V, dV, P) / scale

    ts = np.arange(args.cycles + 1) * T
    sol = solve_ivp(f, (0, ts[-1]), np.zeros(6), method="DOP853", rtol=1e-11, atol=1e-11, t_eval=ts)
    ref = sol.y[0] * 1e-6
    x1, ok, _ = D.boundary_positions(I.IDMParams(alpha=0.0, beta=0.0, gamma=0.0), w, args.cycles)
    x1 = np.asarray(x1)
    for i in range(args.cycles + 1):
        print(
            f"t = {ts[i] * 1e3:5.1f} ms  idm_jax {x1[i] * 1e6:+.6f} um  reference "
            f"{ref[i] * 1e6:+.6f} um  diff {(x1[i] - ref[i]) * 1e9:+.3f} nm"
        )
    print(f"max |diff| = {np.max(np.abs(x1 - ref)) * 1e9:.3f} nm")


if __name__ == "__main__":
    main()
