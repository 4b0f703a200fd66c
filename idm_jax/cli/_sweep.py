"""``idm sweep GRID.json --out results.csv``: a grid of parameters and waveforms."""

from __future__ import annotations

import time

from ._common import check_distinct, check_out_path, report_meta, start_work, write_json


def add_parser(sub):
    p = sub.add_parser(
        "sweep",
        help="simulate a grid of parameters and waveforms (sharded batch)",
        description="Run the cartesian product of a grid of waveform options and model "
        "parameters through one sharded, vmapped batch and write one CSV row per "
        "grid point (grid values, step_per_cycle_um, ...). GRID.json: "
        '{"waveform": {"shape": "ellipse", "direction": "forward", "amplitude": 100, '
        '"period": 0.003, "rise": 0.0005}, "cycles": 10, "set": {"alpha": 0.0}, '
        '"grid": {"amplitude": [60, 80, 100], "p": [1, 2, 3]}}',
    )
    p.add_argument("grid", metavar="GRID.json", help="the grid file")
    p.add_argument(
        "--out", required=True, metavar="CSV", help="output CSV (one row per grid point)"
    )
    p.add_argument(
        "--report",
        default=None,
        metavar="JSON",
        help="also write a JSON summary (the grid, the counts, the package version "
        "and the command line)",
    )
    p.add_argument("--force", action="store_true", help="overwrite --out/--report if they exist")
    p.add_argument(
        "--distributed",
        action="store_true",
        help="join a multi-host JAX job first (idm_jax.initialize_distributed: the "
        "cluster from SLURM or Open MPI, or JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES "
        "and JAX_PROCESS_ID); run the same command on every host: the batch is split "
        "over the devices of all of them and process 0 writes --out and --report",
    )
    p.set_defaults(run=run_sweep_cmd)


def run_sweep_cmd(args):
    from . import CLIError

    check_distinct(out=args.out, report=args.report)
    out = check_out_path(args.out, args.force, [args.grid])
    report = (
        check_out_path(args.report, args.force, [args.grid], option="--report")
        if args.report is not None
        else None
    )
    from ..sweep import GridError, grid_points, load_grid, run_sweep, write_rows

    try:
        grid = load_grid(args.grid)
        n = len(grid_points(grid))
        leader = _join(args) if args.distributed else True
        if leader:
            print(
                f"simulating {n} grid points x {grid['cycles']} cycles (the first batch compiles)",
                flush=True,
            )
        start_work(args)
        t0 = time.perf_counter()
        rows = run_sweep(grid)
    except GridError as exc:
        raise CLIError(str(exc)) from None
    import jax

    if not leader:  # every process holds the whole result; process 0 writes it
        return 0
    out.parent.mkdir(parents=True, exist_ok=True)
    write_rows(out, rows)
    bad = sum(not r["success"] for r in rows)
    seconds = time.perf_counter() - t0
    print(
        f"{n} grid points x {grid['cycles']} cycles on {jax.device_count()} device(s) in "
        f"{seconds:.1f} s" + (f"; {bad} failed (success=false)" if bad else "")
    )
    if report is not None:
        write_json(
            report,
            {
                **report_meta(args),
                "grid": grid,
                "points": n,
                "failed": bad,
                "devices": jax.device_count(),
                "seconds": seconds,
                "csv": str(out),
            },
        )
    print(f"wrote {out}" + (f" and {report}" if report else ""))
    return 0


def _join(args) -> bool:
    """``initialize_distributed()``; True on process 0 (the one that writes)."""
    from . import CLIFailure

    start_work(args)
    from .._sharding import initialize_distributed

    try:
        initialize_distributed()
    except Exception as exc:  # no coordinator, a wrong process count, ...
        raise CLIFailure(f"--distributed: could not join the JAX job ({exc})") from None
    import jax

    return jax.process_index() == 0
