"""Parameter and waveform sweeps through the sharded batch (``idm sweep``).

A grid file (JSON)::

    {"waveform": {"shape": "ellipse", "direction": "forward", "amplitude": 100,
                  "period": 0.003, "rise": 0.0005},
     "cycles": 10,
     "set": {"alpha": 0.0},
     "grid": {"amplitude": [60, 80, 100], "p": [1, 2, 3], "sigma0": [5e5, 1e6, 2e6]}}

`waveform` gives the base drive (``shape`` ellipse/triangle/superellipse, ``p`` for
the superellipse, ``direction``, ``amplitude`` [V], ``period`` [s], ``rise`` [s]);
`set` overrides parameters (docs/model.md) for every point; `grid` maps waveform options or
parameter symbols to lists of values, whose cartesian product is the batch (``p``
turns any shape into that superellipse; ``direction`` and ``shape`` may vary too —
each static combination is one sharded batch). Optional ``"solver": {"rtol": ..,
"atol": .., "pcoeff": .., "icoeff": ..}`` (default: ``DEFAULT_SOLVER``).

Each grid point gives one row: the grid values, then ``step_per_cycle_um`` (net
displacement / cycles), ``net_displacement_um``, ``velocity_mm_per_s``, ``h_final_um``,
``num_steps`` and ``success``.
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import json
import math
from pathlib import Path

import numpy as np

from ._errors import IDMError
from ._params import PARAMETER_TABLE, IDMParams, ParameterError

WAVEFORM_KEYS = ("shape", "direction", "amplitude", "period", "rise", "p")
SHAPES = {"ellipse": 2.0, "triangle": 1.0, "superellipse": None}
RESULT_COLUMNS = (
    "step_per_cycle_um",
    "net_displacement_um",
    "velocity_mm_per_s",
    "h_final_um",
    "num_steps",
    "success",
)
_WAVE_DEFAULTS = {
    "shape": "ellipse",
    "direction": "forward",
    "amplitude": 100.0,
    "period": 3e-3,
    "rise": 5e-4,
}
_SOLVER_KEYS = ("rtol", "atol", "pcoeff", "icoeff", "max_steps_per_ms")


class GridError(IDMError, ValueError):
    """The grid file is malformed (says which key and how to fix it)."""


def load_grid(source) -> dict:
    """Read and validate a grid (a path to JSON, or an already-parsed dict)."""
    if isinstance(source, (str, Path)):
        path = Path(source)
        if not path.is_file():
            raise GridError(f"{path}: no such grid file")
        try:
            grid = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise GridError(f"{path}: not valid JSON ({exc})") from None
    else:
        grid = dict(source)
    if not isinstance(grid, dict):
        raise GridError("the grid file must hold a JSON object")
    unknown = sorted(set(grid) - {"waveform", "cycles", "set", "grid", "solver"})
    if unknown:
        raise GridError(
            f"unknown top-level key(s) {unknown}; use waveform, cycles, set, grid, solver"
        )
    wave = {**_WAVE_DEFAULTS, **grid.get("waveform", {})}
    bad = sorted(set(wave) - set(WAVEFORM_KEYS))
    if bad:
        raise GridError(f"unknown waveform option(s) {bad}; known: {', '.join(WAVEFORM_KEYS)}")
    cycles = grid.get("cycles", 10)
    if isinstance(cycles, bool) or not isinstance(cycles, int) or cycles < 1:
        raise GridError(f"cycles must be a positive integer, got {cycles!r}")
    sets = grid.get("set", {})
    for k in sets:
        if k not in PARAMETER_TABLE:
            raise GridError(f"set: unknown parameter {k!r}; known: {', '.join(PARAMETER_TABLE)}")
    axes = grid.get("grid", {})
    if not isinstance(axes, dict) or not axes:
        raise GridError("grid must map at least one name to a list of values")
    for k, vals in axes.items():
        if k not in WAVEFORM_KEYS and k not in PARAMETER_TABLE:
            raise GridError(
                f"grid key {k!r} is neither a waveform option ({', '.join(WAVEFORM_KEYS)}) "
                f"nor a model parameter symbol ({', '.join(PARAMETER_TABLE)})"
            )
        if not isinstance(vals, list) or not vals:
            raise GridError(f"grid[{k!r}] must be a non-empty list of values")
        if k in ("shape", "direction"):
            ok = SHAPES if k == "shape" else ("forward", "backward")
            for v in vals:
                if v not in ok:
                    raise GridError(f"grid[{k!r}]: {v!r} is not one of {list(ok)}")
        else:
            for v in vals:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise GridError(f"grid[{k!r}]: {v!r} is not a finite number")
    if wave["shape"] not in SHAPES:
        raise GridError(f"waveform shape {wave['shape']!r} is not one of {list(SHAPES)}")
    if wave["shape"] == "superellipse" and "p" not in wave and "p" not in axes:
        raise GridError("a superellipse waveform needs p (in waveform or grid)")
    solver = grid.get("solver", {})
    bad = sorted(set(solver) - set(_SOLVER_KEYS))
    if bad:
        raise GridError(f"unknown solver option(s) {bad}; known: {', '.join(_SOLVER_KEYS)}")
    return {
        "waveform": wave,
        "cycles": cycles,
        "set": dict(sets),
        "grid": dict(axes),
        "solver": dict(solver),
    }


def grid_points(grid: dict) -> list[dict]:
    """The cartesian product of the grid axes, in row-major order of the file's keys."""
    names = list(grid["grid"])
    return [dict(zip(names, combo)) for combo in itertools.product(*grid["grid"].values())]


def _point_drive(grid, point):
    w = {**grid["waveform"], **{k: v for k, v in point.items() if k in WAVEFORM_KEYS}}
    p = w.get("p") if ("p" in point or w["shape"] == "superellipse") else SHAPES[w["shape"]]
    return w["direction"], dict(
        V_max=float(w["amplitude"]), T=float(w["period"]), t_r=float(w["rise"]), p=float(p)
    )


def run_sweep(grid, *, mesh=None) -> list[dict]:
    """Simulate every grid point (sharded batches) and return one row dict per point."""
    from . import waveforms as W
    from ._model import IDM
    from ._sharding import fetch, simulate_batch, stack
    from ._simulate import DEFAULT_SOLVER

    grid = load_grid(grid)
    cycles = grid["cycles"]
    config = dataclasses.replace(DEFAULT_SOLVER, **grid["solver"])
    points = grid_points(grid)
    models, drives = [], []
    for i, pt in enumerate(points):
        over = {
            **grid["set"],
            **{k: v for k, v in pt.items() if k in PARAMETER_TABLE and k not in WAVEFORM_KEYS},
        }
        try:
            models.append(IDM(IDMParams(**{k: float(v) for k, v in over.items()})))
            direction, kw = _point_drive(grid, pt)
            drives.append((direction, W.Superellipse(direction=direction, **kw)))
        except ParameterError as exc:
            raise GridError(f"grid point {i} {pt}: {exc}") from None
    rows = [None] * len(points)
    for direction in ("forward", "backward"):
        idx = [i for i, (d, _) in enumerate(drives) if d == direction]
        if not idx:
            continue
        tr = simulate_batch(
            stack([models[i] for i in idx]),
            stack([drives[i][1] for i in idx]),
            cycles,
            config=config,
            mesh=mesh,
            check=False,
        )
        # the whole batch on every process (a multi-host batch spans other hosts' devices)
        x1, h, steps, res = fetch((tr.x1, tr.h, tr.num_steps, tr.result._value))
        ok = res == 0
        for j, i in enumerate(idx):
            net = x1[j, -1] - x1[j, 0]
            T = drives[i][1].T
            rows[i] = {
                **points[i],
                "step_per_cycle_um": net / cycles * 1e6 if ok[j] else float("nan"),
                "net_displacement_um": net * 1e6 if ok[j] else float("nan"),
                "velocity_mm_per_s": (net / (cycles * float(T)) * 1e3 if ok[j] else float("nan")),
                "h_final_um": h[j, -1] * 1e6 if ok[j] else float("nan"),
                "num_steps": int(steps[j]),
                "success": bool(ok[j]),
            }
    return rows


def write_rows(path, rows: list[dict]) -> None:
    """Write sweep rows as CSV (grid columns first, then RESULT_COLUMNS)."""
    names = [k for k in rows[0] if k not in RESULT_COLUMNS] + list(RESULT_COLUMNS)
    with open(path, "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(names)
        for r in rows:
            wr.writerow([_fmt(r[k]) for k in names])


def _fmt(v):
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, np.integer):
        return int(v)
    return v


__all__ = ["GridError", "RESULT_COLUMNS", "grid_points", "load_grid", "run_sweep", "write_rows"]
