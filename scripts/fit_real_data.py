"""Fit the paper's Bouc-Wen model to the real piezo records in data/real/ (README table).

    python scripts/fit_real_data.py [--plots docs/figures] [--json out/real_fit.json]

Model: the PE far below its resonance, x = d33 V - h + x0 with eq. (3) for h
(:func:`idm_jax.fit.quasi_static_bouc_wen`); free: d33, alpha, beta, gamma and the
sensor offset x0. Each record is split in time (case.json's ``fit_split``): the
parameters are fitted on the first part and the RMSE is reported on the rest (the
model runs over the whole record, so the hysteresis state is continuous). For the
micromanipulator the second record (an inverse-compensated drive) is a further,
independent validation with the same parameters. A few starts are tried (Bouc-Wen
least squares has local minima) and the best fit-part cost wins.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from idm_jax.fit import fit_quasi_static, quasi_static_bouc_wen  # noqa: E402
from idm_jax.io import read_case  # noqa: E402


def _starts(V, x):
    span_V = float(np.ptp(V))
    d33 = float(np.ptp(x)) / span_V
    out = []
    for a in (0.1, 0.5, 0.9):
        for b in (2.0,):
            out.append(
                {
                    "d33": d33,
                    "alpha": a,
                    "beta": b / span_V,
                    "gamma": 0.1 * b / span_V,
                    "x0": float(np.mean(x)),
                }
            )
    return out


def fit_record(V, x, t, split):
    fit_mask = (t >= split["fit"][0]) & (t < split["fit"][1])
    best = None
    for s in _starts(V, x):
        try:
            r = fit_quasi_static(V, x, s, mask=fit_mask, max_steps=60)
        except Exception:  # a start that diverges is simply not the best one
            continue
        if np.isfinite(r.cost) and (best is None or r.cost < best.cost):
            best = r
    return best, fit_mask


def _rmse_pct(pred, x, mask):
    e = pred[mask] - x[mask]
    rmse = float(np.sqrt(np.mean(e**2)))
    stroke = float(np.ptp(x[mask]))
    return rmse, 100 * rmse / stroke, stroke


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT / "data" / "real")
    ap.add_argument("--plots", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    rows, out = [], {}
    for name in ("piezo_actuator_150V_1Hz_sindy", "piezo_micromanipulator_dbo"):
        case_dir = args.data / name
        case = read_case(case_dir)
        split = json.loads((case_dir / "case.json").read_text())["fit_split"]
        rec = case.recordings[0]
        t = rec.t  # fit_split is on the recording's own time axis
        t0 = time.perf_counter()
        res, fit_mask = fit_record(rec.V, rec.x, t, split)
        el = time.perf_counter() - t0
        val_mask = (t >= split["validate"][0]) & (t <= split["validate"][1])
        pred = res.predictions["all"]
        r_fit = _rmse_pct(pred, rec.x, fit_mask)
        r_val = _rmse_pct(pred, rec.x, val_mask)
        lin = np.polyfit(rec.V[fit_mask], rec.x[fit_mask], 1)
        r_lin = _rmse_pct(np.polyval(lin, rec.V), rec.x, val_mask)
        entry = {
            "params": {k: {"value": res.values[k], "stderr": res.stderr[k]} for k in res.names},
            "fit": {"file": rec.name, "rmse": r_fit[0], "pct": r_fit[1]},
            "validate": {"file": rec.name, "rmse": r_val[0], "pct": r_val[1], "stroke": r_val[2]},
            "linear_validate_pct": r_lin[1],
            "warnings": res.warnings,
            "time_s": el,
        }
        rows.append((name, rec.name, "fit", *r_fit, r_lin[1] if False else None))
        rows.append((name, rec.name, "validate", *r_val, r_lin[1]))
        extra = []
        for other in case.recordings[1:]:
            p = res.model
            pr = np.asarray(
                quasi_static_bouc_wen(
                    other.V, p["d33"], p["alpha"], p["beta"], p["gamma"], p["x0"]
                )[0]
            )
            m = np.ones(len(other), bool)
            m[: int(0.05 * len(other))] = False  # the first 5 %: h's unknown start
            r_o = _rmse_pct(pr, other.x, m)
            r_ol = _rmse_pct(np.polyval(lin, other.V), other.x, m)
            rows.append((name, other.name, "validate (other record)", *r_o, r_ol[1]))
            extra.append((other, pr))
            entry[f"validate_{other.name}"] = {"rmse": r_o[0], "pct": r_o[1]}
        out[name] = entry
        if args.plots is not None:
            _plot(args.plots, name, rec, t, pred, fit_mask, val_mask, extra)
    print(
        "| record | file | part | RMSE [um] | RMSE [% of stroke] | stroke [um] | "
        "straight line [% of stroke] |"
    )
    print("|---|---|---|---|---|---|---|")
    for name, f, part, rmse, pct, stroke, lin in rows:
        lin_s = "" if lin is None else f"{lin:.2f}"
        print(
            f"| {name} | {f} | {part} | {rmse * 1e6:.3f} | {pct:.2f} | {stroke * 1e6:.1f} | "
            f"{lin_s} |"
        )
    for name, e in out.items():
        print(
            f"{name}: "
            + ", ".join(
                f"{k} = {v['value']:.5g} +- {v['stderr']:.2g}" for k, v in e["params"].items()
            )
            + f"  ({e['time_s']:.1f} s)"
        )
        for w in e["warnings"]:
            print(f"  warning: {w}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2) + "\n")


def _plot(folder: Path, name, rec, t, pred, fit_mask, val, extra):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    n = 2 + len(extra)
    fig, ax = plt.subplots(1, n, figsize=(4.6 * n, 3.8))
    ax[0].plot(t, rec.x * 1e6, color="0.6", lw=0.8, label="data")
    ax[0].plot(t, pred * 1e6, color="C0", lw=0.8, label="Bouc-Wen")
    ax[0].axvspan(t[fit_mask][0], t[fit_mask][-1], color="C2", alpha=0.1, label="fit part")
    ax[0].set_xlabel("t [s]")
    ax[0].set_ylabel("x [um]")
    ax[0].legend(fontsize=8)
    ax[1].plot(rec.V[val], rec.x[val] * 1e6, ".", ms=1.5, color="0.6", label="data (validation)")
    ax[1].plot(rec.V[val], pred[val] * 1e6, "-", lw=0.6, color="C0", label="Bouc-Wen")
    ax[1].set_xlabel("V [V]")
    ax[1].legend(fontsize=8)
    for a, (other, pr) in zip(ax[2:], extra):
        a.plot(other.V, other.x * 1e6, ".", ms=1.0, color="0.6", label=other.name)
        a.plot(other.V, pr * 1e6, "-", lw=0.4, color="C1", label="same parameters")
        a.set_xlabel("V [V]")
        a.legend(fontsize=8)
    fig.suptitle(name)
    fig.tight_layout()
    fig.savefig(folder / f"real_{name}.png", dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
