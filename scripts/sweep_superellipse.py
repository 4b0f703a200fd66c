"""Map of the step per cycle over the superellipse family (p, t_r/T) — issue 4, item 4.

For each exponent p and rise fraction t_r/T on a grid, simulate the drive at the default
solver tolerance and record the mean step per cycle after the start-up transient.
Writes a CSV (p, rise_fraction, step_per_cycle_um, mean_velocity_mm_s) and a PNG.

    python scripts/sweep_superellipse.py --direction forward \
        --out docs/design/superellipse_map_forward.csv \
        --png docs/design/superellipse_map_forward.png

Hysteresis is off by default (``--set alpha=...`` to turn it on); V_max = 100 V,
T = 3 ms. About 1 minute for the default 12 x 12 grid on 2 cores.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import idm_jax as I
from idm_jax import design as D, waveforms as W
from idm_jax.cli._common import parse_sets


def sweep(
    params,
    direction="forward",
    ps=None,
    rises=None,
    V_max=100.0,
    T=3e-3,
    cycles=8,
    skip=2,
    progress=True,
):
    """Step per cycle [m] on the grid ``ps x rises`` (rows: p, columns: t_r/T)."""
    ps = np.geomspace(0.5, 6.0, 12) if ps is None else np.asarray(ps, dtype=float)
    rises = np.linspace(0.05, 0.6, 12) if rises is None else np.asarray(rises, dtype=float)
    step = np.full((ps.size, rises.size), np.nan)
    t0 = time.perf_counter()
    for i, p in enumerate(ps):
        for j, r in enumerate(rises):
            w = W.superellipse(p=float(p), direction=direction, V_max=V_max, T=T, t_r=float(r) * T)
            step[i, j] = D.step_per_cycle(params, w, cycles, skip)["step_per_cycle"]
        if progress:
            print(
                f"  p = {p:.3g}: {np.round(step[i] * 1e6, 3)} um  "
                f"({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
    return ps, rises, step


def plot(ps, rises, step, direction, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5))
    s = step * 1e6 * (1 if direction == "forward" else -1)
    m = ax.pcolormesh(rises, ps, s, shading="nearest", cmap="viridis")
    ax.set_yscale("log")
    ax.set_xlabel("rise fraction t_r / T")
    ax.set_ylabel("superellipse exponent p")
    i, j = np.unravel_index(np.nanargmax(s), s.shape)
    ax.plot(rises[j], ps[i], "r*", ms=12, label=f"best {s[i, j]:.3f} um")
    ax.plot(1 / 6, 2.0, "wo", label="paper's ellipse")
    ax.plot(1 / 6, 1.0, "ws", label="paper's triangle")
    ax.legend(loc="upper right", fontsize=8)
    fig.colorbar(m, label=f"{direction} step per cycle [um]")
    ax.set_title(f"{direction}: step per cycle, 100 V, T = 3 ms")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--direction", choices=["forward", "backward"], default="forward")
    ap.add_argument("--n-p", type=int, default=12)
    ap.add_argument("--n-rise", type=int, default=12)
    ap.add_argument("--p-range", type=float, nargs=2, default=(0.5, 6.0))
    ap.add_argument("--rise-range", type=float, nargs=2, default=(0.05, 0.6))
    ap.add_argument("--cycles", type=int, default=8)
    ap.add_argument("--skip", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--out", type=Path, required=True, help="CSV")
    ap.add_argument("--png", type=Path, default=None)
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args(argv)
    for path in (args.out, args.png):
        if path is not None and path.exists() and not args.force:
            raise SystemExit(f"{path} exists: pass --force to overwrite")
    sets = {"alpha": 0.0, "beta": 0.0, "gamma": 0.0, **parse_sets(args.set)}
    params = I.IDMParams(**sets)
    ps = np.geomspace(*args.p_range, args.n_p)
    rises = np.linspace(*args.rise_range, args.n_rise)
    ps, rises, step = sweep(params, args.direction, ps, rises, cycles=args.cycles, skip=args.skip)
    P, R = np.meshgrid(ps, rises, indexing="ij")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    arr = np.column_stack([P.ravel(), R.ravel(), step.ravel() * 1e6, step.ravel() / 3e-3 * 1e3])
    np.savetxt(
        args.out,
        arr,
        delimiter=",",
        comments="",
        header="p,rise_fraction,step_per_cycle_um,mean_velocity_mm_s",
        fmt="%.10g",
    )
    s = step * (1 if args.direction == "forward" else -1)
    i, j = np.unravel_index(np.nanargmax(s), s.shape)
    print(f"best: p = {ps[i]:.3g}, t_r/T = {rises[j]:.3g}: {step[i, j] * 1e6:+.4f} um/cycle")
    print(f"wrote {args.out}")
    if args.png is not None:
        plot(ps, rises, step, args.direction, args.png)
        print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
