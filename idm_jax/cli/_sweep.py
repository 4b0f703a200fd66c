"""``idm sweep GRID.json --out results.csv``: a grid of parameters and waveforms."""

from __future__ import annotations

import time

from ._common import check_out_path


def add_parser(sub):
    p = sub.add_parser(
        "sweep", help="simulate a grid of parameters and waveforms (sharded batch)",
        description="Run the cartesian product of a grid of waveform options and MODEL.md "
                    "parameters through one sharded, vmapped batch and write one CSV row per "
                    "grid point (grid values, step_per_cycle_um, ...). GRID.json: "
                    '{"waveform": {"shape": "ellipse", "direction": "forward", "amplitude": 100, '
                    '"period": 0.003, "rise": 0.0005}, "cycles": 10, "set": {"alpha": 0.0}, '
                    '"grid": {"amplitude": [60, 80, 100], "p": [1, 2, 3]}}')
    p.add_argument("grid", metavar="GRID.json", help="the grid file")
    p.add_argument("--out", required=True, help="output CSV (one row per grid point)")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    p.set_defaults(run=run_sweep_cmd)


def run_sweep_cmd(args):
    import jax

    from ..sweep import GridError, grid_points, load_grid, run_sweep, write_rows
    from . import CLIError

    try:
        grid = load_grid(args.grid)
    except GridError as exc:
        raise CLIError(str(exc)) from None
    out = check_out_path(args.out, args.force)
    n = len(grid_points(grid))
    t0 = time.perf_counter()
    try:
        rows = run_sweep(grid)
    except GridError as exc:
        raise CLIError(str(exc)) from None
    write_rows(out, rows)
    bad = sum(not r["success"] for r in rows)
    print(f"{n} grid points x {grid['cycles']} cycles on {jax.device_count()} device(s) in "
          f"{time.perf_counter() - t0:.1f} s" + (f"; {bad} failed (success=false)" if bad else ""))
    print(f"wrote {out}")
    return 0
