#!/usr/bin/env python
"""The chain a lab runs: identify, compensate, replay on the device (docs/identification.md).

For each seed, tests/independent.py draws a device and simulates its five recordings
(scipy, zero-order-hold 12-bit command, white + 1/f noise, nuisance constants perturbed);
`idm_jax.identify` fits them with no start values; `idm_jax.compensator.compensate`
builds the feedforward drive for the forward ellipse from the *identified* parameters;
and the device itself (the independent scipy model with its true constants) is driven
by that drive as a DA converter plays it. A row: the displacement loss
``100 (s0 - s) / s0`` of the plain drive and of the compensated one, where ``s0`` is the
step per cycle the same device would make without hysteresis, beside the loss left by a
compensator built from the *true* parameters (what the compensator itself costs). A
device whose loop needs more than the amplifier's +-200 V to compensate is reported as
clipped (its loss is that of the clipped drive).

    python scripts/identify_compensate.py OUT_DIR [--seeds 101 102 ...] [--cycles 10]
"""

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import independent  # noqa: E402
from reference import DEFAULTS  # noqa: E402

import idm_jax as I  # noqa: E402
from idm_jax import compensator, waveforms  # noqa: E402
from idm_jax.io import read_case  # noqa: E402

FS = 100e3


def _loss(s, s0):
    return 100.0 * (s0 - s) / s0


def chain(folder, seed, cycles, plan=independent.PLAN_FULL, fs=FS):
    """One device: identify its recordings, compensate, replay. Returns a table row."""
    truth = independent.make(folder, seed, plan=plan, fs=fs)
    P = {**DEFAULTS, **truth["device"]}
    case = read_case(folder)
    t0 = time.perf_counter()
    res = I.identify(case.recordings, known=case.parameters)
    t_id = time.perf_counter() - t0
    desired = waveforms.ellipse("forward")
    true_params = I.IDMParams(**{k: truth["device"][k] for k in ("alpha", "beta", "gamma", "d33")})
    comp = compensator.compensate(res.params, desired, cycles, warn=False)
    comp_true = compensator.compensate(true_params, desired, cycles, warn=False)
    drives = {
        "plain": desired.voltage,
        "compensated": comp.voltage,
        "compensated_true": comp_true.voltage,
    }
    s0 = independent.step_per_cycle(
        *independent.play(desired.voltage, cycles, fs, {**P, "alpha": 0.0})[::2]
    )
    row = {"seed": seed, "success": res.success, "identify_s": round(t_id, 1)}
    row["step_no_hysteresis_um"] = s0 * 1e6
    for name, v in drives.items():
        t, _, x = independent.play(v, cycles, fs, P)
        row[f"loss_{name}_percent"] = round(_loss(independent.step_per_cycle(t, x), s0), 4)
    info = compensator.info(comp)
    row["compensator_V_range"] = [round(info["V_raw_min"], 1), round(info["V_raw_max"], 1)]
    # a device whose loop needs more than the amplifier's +-200 V cannot be compensated
    row["clipped_fraction"] = info["clipped_fraction"]
    row["identified"] = {n: res.values[n] for n in ("d33", "alpha", "beta", "gamma")}
    row["true"] = {n: P[n] for n in ("d33", "alpha", "beta", "gamma")}
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(101, 109)))
    ap.add_argument("--cycles", type=int, default=10)
    args = ap.parse_args(argv)
    rows = []
    for seed in args.seeds:
        row = chain(args.out / f"seed{seed}", seed, args.cycles)
        rows.append(row)
        print(json.dumps(row), flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "identify_compensate.json").write_text(json.dumps(rows, indent=2) + "\n")
    ok = [r for r in rows if r["clipped_fraction"] == 0]
    if ok:
        worst = max(abs(r["loss_compensated_percent"]) for r in ok)
        print(
            f"worst compensated loss over the {len(ok)} devices the amplifier can compensate: "
            f"{worst:.3f} % (goal: at most 1 %)"
        )
    print(f"{len(rows) - len(ok)} of {len(rows)} devices need more than +-200 V (clipped)")


if __name__ == "__main__":
    main()
