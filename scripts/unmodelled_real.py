#!/usr/bin/env python
"""What the paper's Bouc-Wen rig model leaves out of real piezo records
(docs/learned-term.md).

For every case under data/real/ and every recording in it: fit the quasi-static rig model
x = x0 + d33 V - h (Bouc-Wen h) on the case's fit window (case.json's ``fit_split``),
then the same with the learned stroke term (idm_jax.neural.close_gap_rig); report the
RMS error on the fit window and on the validation window, and what the learned term
follows. Usage:

    python scripts/unmodelled_real.py [--out rows.json]
"""

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT / "data" / "real")
    ap.add_argument("--out", type=Path, default=None, help="write the rows as JSON here")
    ap.add_argument(
        "--max-steps", type=int, default=40, help="Levenberg-Marquardt steps of the learned fit"
    )
    args = ap.parse_args(argv)
    from idm_jax import io
    from idm_jax.neural import close_gap_rig

    rows = []
    for case_dir in sorted(p for p in args.data.iterdir() if (p / "case.json").is_file()):
        meta = json.loads((case_dir / "case.json").read_text())
        split = meta.get("fit_split", {})
        case = io.read_case(case_dir)
        for rec in case.recordings:
            # fit_split is on the recording's own time axis; close_gap_rig's windows
            # are from the recording's start
            t, t0 = rec.t - rec.t[0], float(rec.t[0])
            fw = tuple(v - t0 for v in split.get("fit", (t0, t0 + 0.5 * float(t[-1]))))
            vw = tuple(v - t0 for v in split.get("validate", (fw[1] + t0, t0 + float(t[-1]) + 1)))
            t0 = time.perf_counter()
            out = close_gap_rig(rec, fw, validate_window=vw, max_steps=args.max_steps)
            L = out["learned"]
            row = {
                "case": case_dir.name,
                "recording": rec.name,
                "fit_s": list(fw),
                "validate_s": list(vw),
                "bw_fit_nm": 1e9 * L["baseline_rmse_train"],
                "bw_validate_nm": 1e9 * L["baseline_rmse_heldout"],
                "learned_fit_nm": 1e9 * L["rmse_train"],
                "learned_validate_nm": 1e9 * L["rmse_heldout"],
                "noise_nm": 1e9 * L["noise_floor"],
                "inputs": L["inputs"],
                "asymmetry_share": L["asymmetry_share"],
                "dependence": L["dependence"],
                "expression": L["expression"],
                "stroke_nm_rms": 1e9 * L["amplitude"],
                "time_s": time.perf_counter() - t0,
            }
            rows.append(row)
            print(
                f"{row['case']}/{row['recording']}: Bouc-Wen {row['bw_fit_nm']:.0f} / "
                f"{row['bw_validate_nm']:.0f} nm (fit / validate) -> learned "
                f"{row['learned_fit_nm']:.0f} / {row['learned_validate_nm']:.0f} nm; noise "
                f"{row['noise_nm']:.0f} nm; follows {row['inputs']}, asymmetry "
                f"{row['asymmetry_share']:.2f}, dependence {row['dependence']} "
                f"({row['time_s']:.0f} s)",
                flush=True,
            )
    if args.out:
        args.out.write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
