r"""Integrate the quasi-static rig (:class:`idm_jax.QuasiStatic`): a fixed-step scan.

The rig has no time scale of its own (its Bouc-Wen state follows the voltage path,
its effects' lags are slow), so an adaptive solver spends its effort on bookkeeping:
on a 7000-sample record diffrax's Tsit5 takes two steps per sample at ~6 us each
(82 ms), where this scan takes 1 ms. The grid is the drive's corners and the save
times, merged; each interval is smooth and is crossed by `QS_SUBSTEPS` classical
Runge-Kutta steps. An effect's lag shorter than about a third of a substep
(0.1 ms at 1 kHz sampling) is unstable here: such a lag does not show in a
quasi-static record and its refit fails (a non-finite prediction), never silently.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._model import QuasiStatic
from ._params import IDMParams
from ._simulate import (
    DEFAULT_SOLVER,
    FixedBodyTrajectory,
    SimulationError,
    SolverConfig,
    _as_model,
    _save_times,
    _validate_call,
)
from .waveforms import AbstractWaveform

#: Runge-Kutta steps per grid interval (a sample interval, or part of one)
QS_SUBSTEPS = 2


#: where inside an interval the drive is read at its ends (a piecewise drive's piece is
#: the interval's own, not the neighbour's that starts at the same corner)
_INSIDE = 1e-9


def _nodes(substeps: int) -> np.ndarray:
    """The Runge-Kutta nodes across an interval, in [0, 1]: 2 substeps + 1 of them."""
    s = np.linspace(0.0, 1.0, 2 * substeps + 1)
    return np.clip(s, _INSIDE, 1.0 - _INSIDE)


def _rk4(model: QuasiStatic, y, a, b, drives, substeps: int):
    """`substeps` classical Runge-Kutta steps across the smooth interval [a, b], the
    drive read beforehand at the :func:`_nodes` (`drives`: a Drive of node arrays)."""
    h = (b - a) / substeps
    s = a + (b - a) * jnp.asarray(_nodes(substeps))

    def f(j, u):  # an increment per unit tau
        d = jax.tree.map(lambda v: v[j], drives)
        return model.rates(s[j], u, d)

    for i in range(substeps):  # unrolled: a loop per substep costs more than the step
        k1 = f(2 * i, y)
        k2 = f(2 * i + 1, y + 0.5 * h * k1)
        k3 = f(2 * i + 1, y + 0.5 * h * k2)
        k4 = f(2 * i + 2, y + h * k3)
        y = y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y


@functools.partial(jax.jit, static_argnames=("cycles", "config", "max_steps"))
def _simulate_quasi_static_jit(
    model: QuasiStatic, waveform, cycles: int, ts, config: SolverConfig, max_steps: int
):
    """The scan behind :func:`simulate_quasi_static` (`config` and `max_steps` are
    accepted for the fits' common call and not used: the grid fixes the steps)."""
    del config, max_steps
    t1 = waveform.tau_span(cycles)
    taus = jnp.clip(waveform.tau_of_t(ts), 0.0, t1)
    corners = jnp.clip(jnp.ravel(waveform.corners(cycles)), 0.0, t1)
    grid = jnp.sort(jnp.concatenate([jnp.zeros(1), corners, taus]))

    a, b = grid[:-1], grid[1:]
    # the drive at every node of every interval, read in one vectorised pass (inside
    # the loop its gathers would cost ten times the step itself)
    at = a[:, None] + (b - a)[:, None] * jnp.asarray(_nodes(QS_SUBSTEPS))[None, :]
    drives = jax.vmap(jax.vmap(waveform.drive))(at)

    def step(y, xs):
        a_, b_, d_ = xs
        y1 = _rk4(model, y, a_, b_, d_, QS_SUBSTEPS)
        return y1, y1

    y0 = model.initial_state()
    _, ys = jax.lax.scan(step, y0, (a, b, drives))
    ys = jnp.concatenate([y0[None], ys])
    idx = jnp.searchsorted(grid, taus, side="right", method="sort") - 1
    idx = jnp.clip(idx, 0, grid.size - 1)
    ys = ys[idx]
    drives = jax.vmap(waveform.drive)(taus)
    p = model.params
    V_pe = jax.vmap(model.pe_voltage)(drives.t, ys, drives.V)
    x = jax.vmap(model.measure)(drives.t, ys, drives.V)
    x = jnp.where(jnp.all(jnp.isfinite(ys), axis=1), x, jnp.nan)
    return FixedBodyTrajectory(
        t=drives.t,
        V=drives.V,
        xp=jax.vmap(model.x_p)(drives.t, ys, drives.V),
        vp=jnp.zeros_like(drives.t),
        h=ys[:, 0],
        F_p=p.k_p * p.d33 * V_pe,
        num_steps=jnp.asarray(grid.size - 1),
        result=jnp.asarray(0),
        x=x,
        extra=ys[:, 1:],
    )


def simulate_quasi_static(
    params: IDMParams | QuasiStatic | None,
    waveform: AbstractWaveform,
    cycles: int = 1,
    *,
    ts=None,
    dt_save=None,
    n_per_cycle: int = 100,
    config: SolverConfig = DEFAULT_SOLVER,
) -> FixedBodyTrajectory:
    r"""Simulate the fixed-body rig far below the PE's resonance
    (:class:`idm_jax.QuasiStatic`: $x_p = d_{33} V - h + S$); arguments as
    :func:`simulate` (`config` is not used: a fixed-step scan between the drive's
    corners and the save times). ``vp`` is zero: the model has no inertia."""
    _validate_call(waveform, cycles)
    model = _as_model(params, QuasiStatic)
    ts = _save_times(waveform, cycles, ts, dt_save, n_per_cycle)
    traj = _simulate_quasi_static_jit(model, waveform, int(cycles), ts, config, 0)
    if not any(isinstance(a, jax.core.Tracer) for a in jax.tree_util.tree_leaves(traj.x)):
        if not np.all(np.isfinite(np.asarray(traj.x))):
            raise SimulationError(
                "the quasi-static rig's state became NaN or inf: an effect's time "
                "constant is shorter than the grid resolves (a third of a sample "
                "interval / QS_SUBSTEPS), or the parameters are non-physical"
            )
    return eqx.tree_at(lambda tr: tr.xp, traj, traj.xp)
