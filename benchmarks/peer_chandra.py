"""The published sparse-regression model of the 150 V actuator record, replayed and refitted.

    python benchmarks/peer_chandra.py [--data data/real/piezo_actuator_150V_1Hz_sindy]
        [--fit 7 9] [--validate 9 10] [--json OUT.json]

Chandra et al. (2023), "Discovery of sparse hysteresis models for piezoelectric
materials" (the source of the record; their script ``Exp6_Real_Piezo.py``) found by
SINDy one state and five terms (y in um, V in V, t in s):

    dy/dt = -0.176 - 2.388 y + 0.581 V + 0.119 dV/dt - 0.076 y|y|

This script (numpy and scipy only: it shares nothing with idm_jax) prints the RMS
error on the validate window of

- ``published``: the coefficients above, integrated from the measured y at the start
  of the fit window;
- ``refit_sindy``: the same five-term form refitted by their method (least squares of
  a smoothed dy/dt on the five terms, fit window only);
- ``refit_simulation``: the five coefficients refitted by simulation error on the fit
  window (scipy least_squares from the regression's coefficients; a stronger peer than
  their own regression).

``peer_um`` is the best of the three; on a window other than the published one's (7-9
s) only the two refits are fitted on the same data as the model they are compared with.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares
from scipy.signal import savgol_filter

ROOT = Path(__file__).resolve().parents[1]
PUBLISHED = np.array([-0.176, -2.388, 0.581, 0.119, -0.076])


def read(folder: Path):
    """(t [s], V [V], y [um]) of the case's first recording."""
    meta = json.loads((folder / "case.json").read_text())
    f = folder / meta["recordings"][0]["file"]
    lines = [ln for ln in f.read_text().splitlines() if ln and not ln.startswith("#")]
    head = lines[0].split(",")
    a = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    col = {k: a[:, head.index(k)] for k in ("t", "V", "x")}
    return col["t"], col["V"], col["x"] * 1e6


def library(y, V, dV):
    return np.stack([np.ones_like(y), y, V, dV, y * np.abs(y)], axis=-1)


def simulate(c, t, V, dV, y0):
    """Integrate dy/dt = library(y, V, dV) @ c along the samples (V, dV linear)."""

    def rhs(tt, y):
        v = np.interp(tt, t, V)
        dv = np.interp(tt, t, dV)
        return [c[0] + c[1] * y[0] + c[2] * v + c[3] * dv + c[4] * y[0] * abs(y[0])]

    sol = solve_ivp(rhs, (t[0], t[-1]), [y0], t_eval=t, rtol=1e-8, atol=1e-10, max_step=5e-3)
    if not sol.success or sol.y.shape[1] != t.size:
        return np.full(t.size, np.nan)
    return sol.y[0]


def run(folder: Path, fit_window, validate_window) -> dict:
    """The three peers' validate RMSE [um] and coefficients (module docstring)."""
    t, V, y = read(folder)
    dV = np.gradient(V, t)
    f0, f1 = fit_window
    v0, v1 = validate_window
    run = (t >= f0) & (t <= max(f1, v1))
    tr, Vr, dVr, yr = t[run], V[run], dV[run], y[run]
    fit = tr < f1
    val = (tr >= v0) & (tr <= v1)

    def rmse(c):
        pred = simulate(c, tr, Vr, dVr, yr[0])
        return float(np.sqrt(np.mean((pred - yr)[val] ** 2)))

    out = {"published": {"coefficients": PUBLISHED.tolist(), "validate_rmse_um": rmse(PUBLISHED)}}
    dt = float(np.median(np.diff(tr)))
    win = max(5, int(round(0.05 / dt)) | 1)  # a 50 ms Savitzky-Golay window
    dy = savgol_filter(yr, win, 3, deriv=1, delta=dt)
    c_sindy = np.linalg.lstsq(library(yr, Vr, dVr)[fit], dy[fit], rcond=None)[0]
    out["refit_sindy"] = {"coefficients": c_sindy.tolist(), "validate_rmse_um": rmse(c_sindy)}
    tf, Vf, dVf, yf = tr[fit], Vr[fit], dVr[fit], yr[fit]

    def res(c):
        p = simulate(c, tf, Vf, dVf, yf[0])
        return np.where(np.isfinite(p), p - yf, 1e3)

    # from the regression's coefficients: the published ones were fitted on other data
    c_sim = least_squares(res, c_sindy, x_scale="jac", max_nfev=200).x
    out["refit_simulation"] = {"coefficients": c_sim.tolist(), "validate_rmse_um": rmse(c_sim)}
    out["window"] = {"fit": [f0, f1], "validate": [v0, v1]}
    out["peer_um"] = min(v["validate_rmse_um"] for k, v in out.items() if k != "window")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT / "data/real/piezo_actuator_150V_1Hz_sindy")
    ap.add_argument("--fit", type=float, nargs=2, default=(7.0, 9.0))
    ap.add_argument("--validate", type=float, nargs=2, default=(9.0, 10.0))
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    out = run(args.data, args.fit, args.validate)
    for k, v in out.items():
        if not isinstance(v, dict) or "coefficients" not in v:
            continue
        cs = ", ".join(f"{c:+.4g}" for c in v["coefficients"])
        print(f"{k:>17s}: validate rmse {v['validate_rmse_um']:.4f} um   ({cs})")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
