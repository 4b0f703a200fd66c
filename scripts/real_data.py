"""The README's real-data table: `idm diagnose` on every case of data/real/, beside the
published sparse-regression model of the 150 V actuator record.

    python scripts/real_data.py [--data data/real] [--json OUT.json] [--plots DIR]

For every case: the diagnosis (:func:`idm_jax.diagnose.diagnose`, its defaults, no
learned term) with the case's ``fit_split`` and ``role``; the RMS error of the paper's
model and of the final one on the fit windows and on the validate samples; the noise
floor; the effects named. For the actuator the peer (benchmarks/peer_chandra.py:
published coefficients, and refitted on the same windows) is run on the same split,
and once more on a split whose fit window starts with the drive switched on from rest
(:data:`FROM_REST`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: the actuator again, on a split whose fit window starts at rest (the drive is switched
#: on at 3.257 s): (fit, validate) [s]
FROM_REST = ((3.0, 6.0), (6.0, 10.0))
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT / "data" / "real")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--plots", type=Path, default=None)
    args = ap.parse_args(argv)
    from benchmarks import peer_chandra
    from idm_jax import io
    from idm_jax.diagnose import diagnose, plot

    rows = []
    runs = []
    for case_dir in sorted(p for p in args.data.iterdir() if (p / "case.json").is_file()):
        case = io.read_case(case_dir)
        if case.recordings[0].experiment == "spring_slider":
            continue  # the friction records have their own page (docs/spring-slider.md)
        runs.append((case_dir.name, case_dir, case))
        if case_dir.name == "piezo_actuator_150V_1Hz_sindy":  # a window from rest
            recs = [
                dataclasses.replace(r, fit_window=FROM_REST[0], validate_window=FROM_REST[1])
                for r in case.recordings
            ]
            runs.append(
                (
                    case_dir.name + " (from rest)",
                    case_dir,
                    dataclasses.replace(case, recordings=recs),
                )
            )
    for label, case_dir, case in runs:
        t0 = time.perf_counter()
        d = diagnose(case, learn=False)
        rep = d.report()
        row = {
            "case": label,
            "fit_nm": [1e9 * rep["baseline"]["rmse"], 1e9 * rep["final"]["rmse"]],
            "validate_nm": [
                1e9 * (rep["baseline"].get("validate_rmse") or float("nan")),
                1e9 * (rep["final"].get("validate_rmse") or float("nan")),
            ],
            "validate_by_recording_nm": {
                k: [
                    1e9 * (v or float("nan")),
                    1e9 * (rep["final"]["validate_rmse_by_recording"].get(k) or float("nan")),
                ]
                for k, v in rep["baseline"].get("validate_rmse_by_recording", {}).items()
            },
            "noise_nm": 1e9 * d.noise,
            "detected": rep["detected"],
            "unmodelled": rep["unmodelled"],
            "time_s": time.perf_counter() - t0,
            "verdict": d.verdict(),
        }
        if case_dir.name == "piezo_actuator_150V_1Hz_sindy":
            split = case.recordings[0]
            peer = peer_chandra.run(case_dir, split.fit_window, split.validate_window)
            row["peer_nm"] = {
                k: 1e3 * v["validate_rmse_um"]
                for k, v in peer.items()
                if isinstance(v, dict) and "validate_rmse_um" in v
            }
        rows.append(row)
        named = (
            ", ".join(
                f"{e['effect']} ({', '.join(f'{k}={v:.3g}' for k, v in e['params'].items())})"
                for e in rep["detected"]
            )
            or "none"
        )
        print(
            f"{row['case']}: fit {row['fit_nm'][0]:.1f} -> {row['fit_nm'][1]:.1f} nm, "
            f"validate {row['validate_nm'][0]:.1f} -> {row['validate_nm'][1]:.1f} nm, "
            f"noise {row['noise_nm']:.1f} nm; named: {named}; "
            + (f"peer {row['peer_nm']}; " if "peer_nm" in row else "")
            + "".join(
                f"{k}: {a:.1f} -> {b:.1f} nm; "
                for k, (a, b) in row["validate_by_recording_nm"].items()
            )
            + f"{row['time_s']:.0f} s",
            flush=True,
        )
        if args.plots:
            args.plots.mkdir(parents=True, exist_ok=True)
            for name, fig in plot(d).items():
                fig.savefig(args.plots / f"{label.replace(' ', '_')}_{name}", dpi=110)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
