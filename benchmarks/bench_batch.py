"""Batch throughput: cycles per second of vmapped batches of 1, 16, 256, 1024, 4096
parameter sets (issue 7 item 1), through idm_jax.simulate_batch (sharded over every
device JAX sees; on this CPU, one).

Each lane has its own sigma0 and amplitude (spread +-20 %), final state only. Throughput
= lanes x cycles / wall time (min of repeats, after compilation). A vmapped diffrax
loop runs until its slowest lane is done, so the table also gives the lanes' spread
of step counts.

    python benchmarks/bench_batch.py [--cycles 2] [--sizes 1 16 256 1024] [--long] [--fast]
        [--default-config]
"""

from __future__ import annotations

import argparse

import numpy as np
from _common import I, W, machine, save_json, table, timeit


def batch(n, seed=0):
    rng = np.random.default_rng(seed)
    s0 = 1e6 * rng.uniform(0.8, 1.2, n)
    V = 100.0 * rng.uniform(0.8, 1.2, n)
    params = I.stack([I.IDM(I.IDMParams(alpha=0.0, sigma0=s)) for s in s0])
    waves = I.stack([W.ellipse(V_max=v) for v in V])
    return params, waves


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--cycles", type=int, default=2)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 16, 256, 1024])
    ap.add_argument("--long", action="store_true", help="add the 4096-lane batch")
    ap.add_argument("--fast", action="store_true", help="FAST_SOLVER instead of TSIT5_SOLVER")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument(
        "--default-config",
        action="store_true",
        help="SolverConfig() (the user's default: UnrolledDopri8, 1e-6, PI) instead",
    )
    ap.add_argument(
        "--diffrax",
        action="store_true",
        help="diffrax.Tsit5 (TSIT5_SOLVER) instead of idm_jax.UnrolledTsit5",
    )
    a = ap.parse_args(argv)
    cfg = I.FAST_SOLVER if a.fast else I.TSIT5_SOLVER
    if a.default_config:
        cfg = I.SolverConfig()
    elif not a.diffrax:  # the same tolerances, the unrolled Tsit5 (RESULTS.md's table)
        import equinox as eqx

        cfg = eqx.tree_at(lambda c: c.solver, cfg, I.UnrolledTsit5())
    if a.long and 4096 not in a.sizes:
        a.sizes.append(4096)
    import jax

    print(f"# bench_batch on {machine()}, {jax.device_count()} device(s)")
    if a.default_config:
        setting = "SolverConfig() (UnrolledDopri8, rtol = atol = 1e-6, PI)"
    else:
        setting = (
            f"{'FAST' if a.fast else 'TSIT5'}_SOLVER tolerances, "
            f"{'diffrax.Tsit5' if a.diffrax else 'UnrolledTsit5'}"
        )
    print(f"{a.cycles} cycles per lane, {setting}, min of {a.repeats} runs\n")
    rows, res, base = [], {}, None
    for n in a.sizes:
        params, waves = batch(n)
        first, best, tr = timeit(
            lambda: I.simulate_batch(params, waves, a.cycles, config=cfg).x1, a.repeats
        )
        trs = I.simulate_batch(params, waves, a.cycles, config=cfg)
        steps = np.asarray(trs.num_steps)
        thr = n * a.cycles / best
        base = thr if base is None else base
        res[n] = dict(
            s=best,
            compile_s=first - best,
            cycles_per_s=thr,
            steps_max=int(steps.max()),
            steps_mean=float(steps.mean()),
        )
        rows.append(
            [
                n,
                f"{best:.3f}",
                f"{first - best:.1f}",
                f"{thr:.0f}",
                f"{thr / base:.1f}x",
                f"{steps.mean() / a.cycles:.0f} / {steps.max() / a.cycles:.0f}",
                f"{best / steps.max() / n * 1e9:.0f}",
            ]
        )
        print(f"  batch {n}: {best:.3f} s", flush=True)
    print()
    print(
        table(
            rows,
            [
                "lanes",
                "time [s]",
                "compile [s]",
                "cycles/s",
                "vs 1 lane (target >= 5x)",
                "steps/cycle mean / max",
                "ns per lane-step",
            ],
        )
    )
    print(f"\nwrote {save_json('bench_batch', {'batch': res, 'cycles': a.cycles, 'fast': a.fast})}")


if __name__ == "__main__":
    main()
