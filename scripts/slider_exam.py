"""The spring–slider diagnosis on records idm_jax did not make: a control (LuGre-like
contact, no aging) and a case whose static friction strengthens with age by a power law
(tests/independent_slider.py), four runs each, the fourth held out.

    python scripts/slider_exam.py OUT_DIR

Prints the table of docs/spring-slider.md and writes each report to OUT_DIR.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

from independent_slider import contact, write_case  # noqa: E402

from idm_jax import io, slider  # noqa: E402

M, N = 0.03, 0.03 * 9.81
RUNS = [(200.0, 1e-3), (200.0, 3e-3), (500.0, 1e-3), (500.0, 3e-3)]
CASES = {"control": (0.0, 0), "aging": (0.003 * N, 10)}  # B [N], noise seed


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    a = ap.parse_args(argv)
    rows = []
    for name, (B, seed) in CASES.items():
        c = contact(M, F_kin=0.3 * N, F_st0=0.4 * N, v_str=2e-3, f_contact=200.0, zeta=0.5, B=B)
        folder = write_case(a.out / name, c, RUNS, N, 2.0, seed=seed, validate=(3,))
        t0 = time.perf_counter()
        rep = slider.diagnose(io.read_case(folder))
        dt = time.perf_counter() - t0
        (a.out / f"{name}.json").write_text(json.dumps(rep, indent=1, default=float))
        b, f = rep["baseline"], rep["final"]
        rows.append(
            f"| {name} | {b['params']['mu_s']:.4f} ± {b['stderr']['mu_s']:.4f} | "
            f"{b['params']['mu_k']:.4f} ± {b['stderr']['mu_k']:.4f} | "
            f"{', '.join(d['effect'] for d in rep['detected']) or '—'} | "
            f"{b['rmse'] * 1e3:.3f} / {f['rmse'] * 1e3:.3f} | "
            f"{b['validate_rmse'] * 1e3:.3f} / {f['validate_rmse'] * 1e3:.3f} | {dt:.0f} s |"
        )
    print(
        "| case | mu_s (0.4) | mu_k (0.3) | named | RMSE fit [mN] LuGre / final | "
        "RMSE held out [mN] LuGre / final | time |"
    )
    print("|---|---|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
