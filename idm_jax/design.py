r"""Waveform design by gradient descent through the diffrax solve.

**Objective.** The drive's mean velocity after the start-up transient,

$$\bar v = \frac{x_1(N T) - x_1(k_0 T)}{(N - k_0)\, T},$$

over `cycles` = N periods, skipping the first `skip` = $k_0$ (the main body first
settles into its periodic stick-slip pattern). Positions are saved in *phase time*
at the period boundaries, where phase and physical time agree, so the objective is a
smooth function of every waveform leaf (the period included), differentiated with
`jax.grad` through `diffrax.diffeqsolve`. The sign is flipped for a backward design.

**Constraints** (:class:`Constraints`), all kept *by construction*, so that every
iterate is feasible, not only the last one:

- $|V| \le V_{lim}$ (default 200 V, the amplifier) and $V \ge V_{min}$ (default 0 V);
- a maximum slew rate $|dV/dt| \le S$ (default: none);
- a fixed period, or a free one inside `period_bounds`.

**Families** (:class:`SuperellipseFamily`, :class:`FreeformFamily`) map unconstrained
parameters ``theta`` (a dict of arrays, what optax updates) to a feasible waveform.
Bounded quantities go through a sigmoid. The superellipse's slope is infinite at one
end of its fall for every $p \ne 1$, so under a slew limit the only feasible members
are triangles: the family then fixes $p = 1$ and bounds $V_{max} \le S\,\min(t_r,
T - t_r)$ (it says so with a warning). The free-form family is a K-harmonic Fourier
series normalised to span $[V_{min}, V_{min} + A]$ with $A$ bounded by the amplitude
limit and by $S / \max|g'|$; the extrema are located on a grid and refined by Newton
steps, so they are the true extrema to rounding.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Literal

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from ._config import require_x64
from ._design_family import (
    AbstractFamily as AbstractFamily,
    Constraints as Constraints,
    FreeformFamily as FreeformFamily,
    SuperellipseFamily as SuperellipseFamily,
    _f64,
    _sign,
    _tau_span,
    make_family as make_family,
)
from ._errors import DesignError as DesignError
from ._model import IDM
from ._ode import model_rates, solve_scaled
from ._params import IDMParams
from ._simulate import DEFAULT_SOLVER, FAST_SOLVER, SimulationError, SolverConfig, _run
from .waveforms import AbstractWaveform

_tree_norm = optax.tree.norm

# The inner-loop solver (FAST_SOLVER, from _simulate): looser than the default (1e-8);
# against it the mean velocity of 4 ellipse cycles differs by ~1e-4 relative.

Direction = Literal["forward", "backward"]


# ----------------------------------------------------------------------------------
# Positions at the period boundaries (the objective's building block)
# ----------------------------------------------------------------------------------


def _max_steps(cycles: int, config: SolverConfig, T_max: float = 3e-3) -> int:
    if config.max_steps is not None:
        return int(config.max_steps)
    return int(config.max_steps_per_ms * T_max * 1e3 * cycles) + 4 * cycles + 1000


def _model(params) -> IDM:
    if isinstance(params, IDM):
        return params
    if params is None or isinstance(params, IDMParams):
        return IDM(params)
    raise TypeError(f"expected IDMParams or IDM, got {type(params).__name__}")


@eqx.filter_jit
def _boundary_x1(model: IDM, waveform, cycles: int, ts, config: SolverConfig, max_steps: int):
    # (the signature of the core's jitted solves, so that `_simulate._run` can choose
    # how it is differentiated; `ts` is unused: we save at the period boundaries)
    taus = jnp.stack([jnp.asarray(_tau_span(waveform, k), dtype=float) for k in range(cycles + 1)])
    ys, num_steps, result = solve_scaled(
        model_rates(),  # the general formulas: config.fold is not compiled in here
        model.initial_state(),
        model.state_scale,
        config,
        waveform,
        cycles,
        t1=taus[-1],
        ts=taus,
        max_steps=max_steps,
        args=(model, waveform),
    )
    x1 = ys[:, 0]
    # success as a float (1/0): a boolean output of the core's custom reverse rule
    # would need a derivative of jnp.all under vmap, which JAX does not define
    ok = jnp.where(result == diffrax.RESULTS.successful, 1.0, 0.0) * jnp.min(
        jnp.where(jnp.isfinite(x1), 1.0, 0.0)
    )
    return x1, ok, num_steps


def boundary_positions(
    params,
    waveform: AbstractWaveform,
    cycles: int,
    config: SolverConfig = DEFAULT_SOLVER,
    *,
    T_max: float | None = None,
):
    """x1 [m] at the period boundaries 0, T, ..., N T, a success flag (1.0 / 0.0) and
    the number of solver steps (traceable).

    Works under `jax.grad`/`jax.vmap`; `T_max` [s] sizes the static step budget when
    the period is traced (default: the concrete period, or 3 ms).
    """
    require_x64()
    if T_max is None:
        try:
            T_max = float(waveform.period)
        except (
            TypeError,
            jax.errors.ConcretizationTypeError,
            jax.errors.TracerArrayConversionError,
        ):
            T_max = 3e-3
    model = _model(params)
    max_steps = _max_steps(int(cycles), config, max(T_max, 3e-3))
    # The core's rule (see SolverConfig): forward-mode sensitivities, and under
    # jax.grad a reverse rule assembled from them (diffrax's reverse adjoints
    # disagree with finite differences on this model).
    return _run(_boundary_x1, model, waveform, int(cycles), None, config, max_steps)


def mean_velocity(
    params,
    waveform: AbstractWaveform,
    cycles: int = 4,
    skip: int = 2,
    config: SolverConfig = FAST_SOLVER,
    *,
    T_max: float | None = None,
):
    r"""The mean velocity $\bar v$ [m/s] over cycles `skip`..`cycles` (module docstring).

    Returns ``(v, ok)``; `ok` is False where the solve failed (then `v` is NaN).
    Differentiable in every leaf of `params` and `waveform`.
    """
    if not 0 <= skip < cycles:
        raise DesignError(f"need 0 <= skip < cycles, got skip={skip}, cycles={cycles}")
    x1, ok, _ = boundary_positions(params, waveform, cycles, config, T_max=T_max)
    ok = jax.lax.stop_gradient(ok) > 0.5
    v = (x1[cycles] - x1[skip]) / ((cycles - skip) * waveform.period)
    return jnp.where(ok, v, jnp.nan), ok


def step_per_cycle(
    params,
    waveform: AbstractWaveform,
    cycles: int = 10,
    skip: int = 2,
    config: SolverConfig = DEFAULT_SOLVER,
) -> dict:
    """Mean step per cycle [m] after the transient, with a default-tolerance solve.

    Returns a dict: ``step_per_cycle`` [m], ``mean_velocity`` [m/s], ``steps`` (every
    cycle's step [m]), ``net_displacement`` [m] over all cycles, ``cycles``, ``skip``.
    Raises :class:`SimulationError` when the solve fails.
    """
    if not 0 <= skip < cycles:
        raise DesignError(f"need 0 <= skip < cycles, got skip={skip}, cycles={cycles}")
    x1, ok, nsteps = boundary_positions(params, waveform, cycles, config)
    if not float(ok) > 0.5:
        raise SimulationError(
            f"the IDM solve failed after {int(nsteps)} steps: raise max_steps_per_ms in "
            "SolverConfig or check the parameters"
        )
    x1 = np.asarray(x1)
    T = float(waveform.period)
    step = (x1[cycles] - x1[skip]) / (cycles - skip)
    return {
        "step_per_cycle": float(step),
        "mean_velocity": float(step / T),
        "steps": np.diff(x1).tolist(),
        "net_displacement": float(x1[-1] - x1[0]),
        "cycles": int(cycles),
        "skip": int(skip),
        "T": T,
    }


# ----------------------------------------------------------------------------------
# The optimiser
# ----------------------------------------------------------------------------------


def _batched(params) -> bool:
    return isinstance(params, IDMParams) and jnp.ndim(params.m1) > 0


def _objective(theta, family: AbstractFamily, params, cycles: int, skip: int, config: SolverConfig):
    # Maximise the velocity in the design direction: minimise -sign * v [mm/s].
    w = family.waveform(theta)
    T_max = family.constraints.T_max
    if _batched(params):
        v, ok = jax.vmap(lambda p: mean_velocity(p, w, cycles, skip, config, T_max=T_max))(params)
        v, ok = jnp.mean(v), jnp.all(ok)
    else:
        v, ok = mean_velocity(params, w, cycles, skip, config, T_max=T_max)
    s = 1.0 if family.direction == "forward" else -1.0
    return -s * v * 1e3, (v, ok)


_value_and_grad = eqx.filter_jit(jax.value_and_grad(_objective, has_aux=True))


def objective(
    theta,
    family: AbstractFamily,
    params=None,
    cycles: int = 4,
    skip: int = 2,
    config: SolverConfig = FAST_SOLVER,
):
    """The design loss: ``-sign * mean velocity`` [mm/s] (batched params: the mean).

    Returns ``(loss, (v, ok))``. `params` may be an :class:`IDMParams` whose leaves
    carry a leading batch axis (see :func:`sample_params`): the robust objective.
    """
    params = IDMParams() if params is None else params
    return eqx.filter_jit(_objective)(theta, family, params, cycles, skip, config)


def objective_and_grad(theta, family, params=None, cycles=4, skip=2, config=FAST_SOLVER):
    """``((loss, (v, ok)), dloss/dtheta)`` — one compiled function per family/shape."""
    params = IDMParams() if params is None else params
    return _value_and_grad(theta, family, params, cycles, skip, config)


@dataclass
class DesignResult:
    """The best waveform found, its parameters and the optimisation history."""

    family: AbstractFamily
    theta: dict
    waveform: AbstractWaveform
    history: list[dict] = field(default_factory=list)
    start_velocity: float = float("nan")
    best_velocity: float = float("nan")
    seconds: float = 0.0

    @property
    def improvement(self) -> float:
        return self.best_velocity - self.start_velocity


def optimize(
    family: AbstractFamily,
    params=None,
    theta0: dict | None = None,
    *,
    steps: int = 40,
    learning_rate: float = 0.05,
    cycles: int = 4,
    skip: int = 2,
    config: SolverConfig = FAST_SOLVER,
    callback: Callable[[int, dict], None] | None = None,
) -> DesignResult:
    """Adam on the family's unconstrained parameters; returns the best iterate.

    Every iterate is feasible by construction (see the module docstring). `params`
    may be batched (robust design, the mean velocity over the batch). `callback(i,
    record)` is called after each evaluation (the CLI prints progress with it).
    """
    require_x64()
    params = IDMParams() if params is None else params
    theta = _f64(family.init() if theta0 is None else theta0)
    opt = optax.adam(learning_rate)
    state = opt.init(theta)
    history, best, t0 = [], None, time.perf_counter()
    s = _sign(family.direction)
    for i in range(steps + 1):
        (loss, (v, ok)), g = objective_and_grad(theta, family, params, cycles, skip, config)
        if not bool(ok):
            raise SimulationError(
                f"the IDM solve failed at iteration {i} (waveform "
                f"{family.describe(theta)}): loosen the constraints or raise "
                "max_steps_per_ms in the SolverConfig"
            )
        gnorm = float(_tree_norm(g))
        rec = {
            "iteration": i,
            "mean_velocity": float(v),
            "objective": float(s * v),
            "grad_norm": gnorm,
            "seconds": time.perf_counter() - t0,
            **family.summary(theta),
        }
        history.append(rec)
        if best is None or float(s * v) > best[0]:
            best = (float(s * v), theta)
        if callback is not None:
            callback(i, rec)
        if i == steps or not np.isfinite(gnorm):
            break
        updates, state = opt.update(g, state, theta)
        theta = optax.apply_updates(theta, updates)
    return DesignResult(
        family=family,
        theta=best[1],
        waveform=family.waveform(best[1]),
        history=history,
        start_velocity=history[0]["mean_velocity"],
        best_velocity=s * best[0],
        seconds=time.perf_counter() - t0,
    )


# ----------------------------------------------------------------------------------
# Robust design: a batch of parameters around the nominal ones
# ----------------------------------------------------------------------------------

ROBUST_SPREAD = {"mu_s": 0.15, "mu_k": 0.15, "sigma0": 0.3, "sigma1": 0.3, "v_s": 0.3, "N": 0.1}


def sample_params(
    nominal: IDMParams | None = None, n: int = 8, spread: dict | None = None, seed: int = 0
) -> IDMParams:
    """`n` parameter sets around `nominal`: each named parameter times a log-normal
    factor with the given relative std (default :data:`ROBUST_SPREAD`: friction
    levels, bristle stiffness and damping, Stribeck velocity, normal load). Hysteresis
    parameters may be listed too (they are scaled the same way). mu_s >= mu_k is kept.

    Returns an :class:`IDMParams` whose leaves have shape ``(n,)`` (vmap over it).
    """
    nominal = IDMParams() if nominal is None else nominal
    spread = ROBUST_SPREAD if spread is None else spread
    rng = np.random.default_rng(seed)
    vals = {k: np.full(n, float(v)) for k, v in nominal.to_floats().items()}
    for name, sd in spread.items():
        if name not in vals:
            raise DesignError(f"unknown parameter {name!r} in the robust spread")
        vals[name] = vals[name] * np.exp(sd * rng.standard_normal(n))
    vals["mu_s"] = np.maximum(vals["mu_s"], vals["mu_k"])
    return IDMParams(**vals)


__all__ = [
    "AbstractFamily",
    "Constraints",
    "DesignError",
    "DesignResult",
    "FAST_SOLVER",
    "FreeformFamily",
    "ROBUST_SPREAD",
    "SuperellipseFamily",
    "boundary_positions",
    "make_family",
    "mean_velocity",
    "objective",
    "objective_and_grad",
    "optimize",
    "sample_params",
    "step_per_cycle",
]
