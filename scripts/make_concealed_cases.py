#!/usr/bin/env python
"""Write cases with missing physics concealed in them (idm_jax.synth_cases).

    python scripts/make_concealed_cases.py OUT_DIR [--size full|short] [--seed N] [--pairs]

One folder per case (docs/data-formats.md: case.json + CSV recordings): a clean control, one
case per effect of the vocabulary, an out-of-library case (quadratic drag) and,
with --pairs, two cases with two effects at once. What was concealed is written to
OUT_DIR/truth.json, outside every case folder.
"""

import argparse

from idm_jax.synth_cases import make_suite

ap = argparse.ArgumentParser(
    description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
)
ap.add_argument("out")
ap.add_argument("--size", choices=["full", "short"], default="full")
ap.add_argument("--seed", type=int, default=0)
ap.add_argument("--pairs", action="store_true")
ap.add_argument("--cases", default=None, help="comma-separated subset of case names")
ap.add_argument("--force", action="store_true", help="overwrite existing cases")
a = ap.parse_args()
truth = make_suite(
    a.out,
    size=a.size,
    seed=a.seed,
    pairs=a.pairs,
    overwrite=a.force,
    cases=a.cases.split(",") if a.cases else None,
)
for name, t in truth.items():
    effs = ", ".join(f"{e['effect']}" for e in t["effects"]) or "none"
    print(f"{name:45s} {effs}")
