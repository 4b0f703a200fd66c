"""Integrate the IDM with diffrax: :func:`simulate` and :func:`simulate_fixed_body`.

The solver works in phase time (see :mod:`idm_jax.waveforms`) on the state divided by
its typical magnitude (``state_scale``), so one relative/absolute tolerance pair means
the same thing for nanometre positions and mm/s velocities. It steps onto every corner
of the waveform (``ClipStepSizeController(jump_ts=...)``); that set-up and
:class:`SolverConfig` live in :mod:`idm_jax._ode`, shared with the design objective and
the compensator. The defaults were chosen by
measurement (``benchmarks/choose_default.py``): Dormand-Prince 8 with its stages unrolled
at rtol = atol = 1e-6 on the scaled state, PI step control, keeps x1 within 1 nm of a
tight reference after 100 cycles on sixteen drives and parameter sets, and gradients
within the gradient tests' tolerances, in the fewest steps.
"""

from __future__ import annotations

import functools

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ._config import require_x64
from ._errors import IDMError
from ._fold import guard, with_folds
from ._friction import leuven_bristle_rate
from ._model import IDM, FixedBody, QuasiStatic
from ._ode import (
    DEFAULT_SOLVER as DEFAULT_SOLVER,
    FAST_SOLVER as FAST_SOLVER,
    TSIT5_SOLVER as TSIT5_SOLVER,
    SolverConfig as SolverConfig,
    model_rates,
    solve_scaled,
)
from ._params import IDMParams
from .waveforms import AbstractWaveform


class SimulationError(IDMError, RuntimeError):
    """The ODE solver failed (step limit, step size collapse, non-finite state)."""


class Trajectory(eqx.Module):
    """A stepping-IDM solution sampled at times `t` [s] (fields are arrays, SI units)."""

    t: Float[Array, " k"]
    V: Float[Array, " k"]
    x1: Float[Array, " k"]
    v1: Float[Array, " k"]
    x2: Float[Array, " k"]
    v2: Float[Array, " k"]
    h: Float[Array, " k"]
    z: Float[Array, " k"]
    F_f: Float[Array, " k"]
    F_p: Float[Array, " k"]
    x: Float[Array, " k"]  # what the sensor reads (x1 unless an effect changes it)
    extra: Float[Array, "k m"]  # states of the composed effects
    num_steps: Int[Array, ""]
    result: diffrax.RESULTS

    @property
    def net_displacement(self):
        """x1 at the last sample minus x1 at the first [m]."""
        return self.x1[..., -1] - self.x1[..., 0]

    def columns(self) -> dict[str, np.ndarray]:
        return {
            k: np.asarray(getattr(self, k)) for k in ("t", "V", "x1", "v1", "x2", "v2", "h", "z")
        }


class FixedBodyTrajectory(eqx.Module):
    """A fixed-body rig solution (eq. 6) sampled at times `t` [s]."""

    t: Float[Array, " k"]
    V: Float[Array, " k"]
    xp: Float[Array, " k"]
    vp: Float[Array, " k"]
    h: Float[Array, " k"]
    F_p: Float[Array, " k"]
    num_steps: Int[Array, ""]
    result: diffrax.RESULTS
    x: Float[Array, " k"] | None = None  # what the sensor reads (x_p unless an effect changes it)
    extra: Float[Array, "k m"] | None = None  # states of the composed effects

    def columns(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(getattr(self, k)) for k in ("t", "V", "xp", "vp", "h")}


def _save_times(waveform, cycles, ts, dt_save, n_per_cycle):
    t1 = waveform.duration(cycles)
    if ts is not None:
        return jnp.asarray(ts, dtype=float)
    if dt_save is not None:
        try:
            dur = float(t1)
            n = int(np.floor(dur / float(dt_save) + 1e-9)) + 1
        except (TypeError, jax.errors.ConcretizationTypeError) as exc:
            raise ValueError("dt_save needs a concrete waveform duration; pass ts=") from exc
        return jnp.arange(n, dtype=float) * dt_save
    return jnp.linspace(0.0, 1.0, int(cycles) * int(n_per_cycle) + 1) * t1


def step_budget(waveform, cycles: int, config: SolverConfig) -> int:
    """A static step limit: `max_steps_per_ms` per millisecond plus one per corner."""
    if config.max_steps is not None:
        return int(config.max_steps)
    try:
        ms = float(waveform.duration(cycles)) * 1e3
        n_corners = int(np.size(waveform.corners(cycles)))
    except (TypeError, jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
        ms, n_corners = 3.0 * cycles, 2 * cycles + 1  # traced period: assume ~3 ms
    return int(config.max_steps_per_ms * ms) + n_corners + 1000


def _solve(
    model,
    waveform: AbstractWaveform,
    cycles: int,
    ts,
    config: SolverConfig,
    max_steps: int,
    final_only: bool = False,
):
    fold = config.fold
    t1 = waveform.tau_span(cycles)
    if final_only:
        # Only the end points: no interpolation (about 10 % less time than 100 samples
        # per cycle) and memory independent of the number of cycles.
        taus = jnp.stack([jnp.zeros_like(t1), t1]).astype(float)
        save = None
    else:
        taus = jnp.clip(waveform.tau_of_t(ts), 0.0, t1)
        save = taus
    ys, num_steps, result = solve_scaled(
        model_rates(fold),  # exact exponents as compile-time constants
        model.initial_state(),
        model.state_scale,
        config,
        waveform,
        cycles,
        t1=t1,
        ts=save,
        max_steps=max_steps,
        args=(model, waveform),
    )
    ys = ys * guard(fold, model, waveform)
    ys = jnp.where(jnp.isfinite(ys), ys, jnp.nan)
    return ys, taus, num_steps, result


def _check(result, num_steps, cycles, ys):
    """Raise a clear error at the boundary (or inside jit via eqx.error_if)."""
    msg = (
        "the IDM solve failed ({what}) over {cycles} cycle(s): raise max_steps_per_ms "
        "(or max_steps) in SolverConfig, or loosen rtol/atol; check the parameters for "
        "non-physical values (a negative stiffness, a zero mass)"
    )
    traced = any(isinstance(a, jax.core.Tracer) for a in jax.tree_util.tree_leaves((result, ys)))
    if traced:  # under the caller's jit/vmap/grad: fail inside the computation
        bad = (result != diffrax.RESULTS.successful) | jnp.any(~jnp.isfinite(ys))
        return eqx.error_if(ys, bad, msg.format(what="see diffrax's RESULTS", cycles=cycles))
    res = np.asarray(result._value)
    if int(res) != 0:
        what = diffrax.RESULTS[result]  # the message of diffrax's RESULTS enumeration
        if result == diffrax.RESULTS.max_steps_reached:
            what = f"it hit its step limit after {int(num_steps)} steps"
        raise SimulationError(msg.format(what=what, cycles=cycles))
    if not np.all(np.isfinite(np.asarray(ys))):
        raise SimulationError(msg.format(what="the state became NaN or inf", cycles=cycles))
    return ys


def _trajectory(
    model: IDM,
    waveform,
    cycles: int,
    ts,
    config: SolverConfig,
    max_steps: int,
    final_only: bool = False,
) -> Trajectory:
    """The unchecked, un-jitted solve behind :func:`simulate` (for vmap and sharding)."""
    ys, taus, num_steps, result = _solve(model, waveform, cycles, ts, config, max_steps, final_only)
    drives = jax.vmap(waveform.drive)(taus)
    p = model.params
    V_pe = jax.vmap(model.pe_voltage)(drives.t, ys, drives.V)
    x1, v1, x2, v2, h, z = (ys[:, i] for i in range(6))
    zdot = leuven_bristle_rate(z, v1, p.sigma0, p.F_s, p.F_c, p.v_s, p.n)
    F_f = p.sigma0 * z + p.sigma1 * zdot + p.sigma2 * v1
    x = jax.vmap(model.measure)(drives.t, ys)
    return Trajectory(
        t=drives.t,
        V=drives.V,
        x1=x1,
        v1=v1,
        x2=x2,
        v2=v2,
        h=h,
        z=z,
        F_f=F_f,
        F_p=p.k_p * p.d33 * V_pe,
        x=x,
        extra=ys[:, 6:],
        num_steps=num_steps,
        result=result,
    )


_simulate_jit = jax.jit(
    _trajectory, static_argnames=("cycles", "config", "max_steps", "final_only")
)
_simulate_final_jit = jax.jit(
    functools.partial(_trajectory, final_only=True),
    static_argnames=("cycles", "config", "max_steps"),
)


@functools.partial(jax.jit, static_argnames=("cycles", "config", "max_steps"))
def _simulate_fixed_jit(
    model: FixedBody, waveform, cycles: int, ts, config: SolverConfig, max_steps: int
):
    ys, taus, num_steps, result = _solve(model, waveform, cycles, ts, config, max_steps)
    drives = jax.vmap(waveform.drive)(taus)
    p = model.params
    x = jax.vmap(model.measure)(drives.t, ys)
    return FixedBodyTrajectory(
        t=drives.t,
        V=drives.V,
        xp=ys[:, 0],
        vp=ys[:, 1],
        h=ys[:, 2],
        F_p=p.k_p * p.d33 * drives.V,
        num_steps=num_steps,
        result=result,
        x=x,
        extra=ys[:, 3:],
    )


def _as_model(params, cls):
    if isinstance(params, cls):
        return params
    if params is None or isinstance(params, IDMParams):
        return cls(params)
    if cls in (FixedBody, QuasiStatic) and isinstance(params, (IDM, FixedBody, QuasiStatic)):
        return cls(params.params, params.effects)
    raise TypeError(f"expected IDMParams or {cls.__name__}, got {type(params).__name__}")


def _ad_kind(*trees) -> str | None:
    """'reverse' under jax.grad/vjp/linearize, 'forward' under jvp/jacfwd, else None."""
    kind = None
    for leaf in jax.tree_util.tree_leaves(trees):
        if isinstance(leaf, jax.core.Tracer):
            name = type(leaf).__name__
            if "Linearize" in name:
                return "reverse"
            if "JVP" in name:
                kind = "forward"
    return kind


def resolve_adjoint(config: SolverConfig, *trees) -> SolverConfig:
    """Fill in the automatic adjoint (see :class:`SolverConfig`): ForwardMode."""
    if config.adjoint is not None:
        return config
    return eqx.tree_at(
        lambda c: c.adjoint, config, diffrax.ForwardMode(), is_leaf=lambda x: x is None
    )


@eqx.filter_custom_vjp
def _reverse_via_forward(diff, fn, ts, cycles, config, max_steps):
    """``fn(*diff, cycles, ts, config, max_steps)`` with a reverse-mode rule built from
    forward-mode sensitivities (one vmapped jvp per differentiated scalar), because
    diffrax's reverse-mode adjoints disagree with finite differences on this model
    (see :class:`SolverConfig`); forward-mode sensitivities converge with the tolerance.
    """
    return fn(*diff, cycles, ts, config, max_steps)


@_reverse_via_forward.def_fwd
def _reverse_via_forward_fwd(perturbed, diff, fn, ts, cycles, config, max_steps):
    return fn(*diff, cycles, ts, config, max_steps), None


@_reverse_via_forward.def_bwd
def _reverse_via_forward_bwd(
    residuals, grad_obj, perturbed, diff, fn, ts, cycles, config, max_steps
):
    from jax.flatten_util import ravel_pytree

    dyn, static = eqx.partition(diff, perturbed)
    flat, unravel = ravel_pytree(dyn)

    def out_dot_g(v):
        out = fn(*eqx.combine(unravel(v), static), cycles, ts, config, max_steps)
        pairs = jax.tree_util.tree_map(
            lambda o, g: jnp.sum(o * g) if (g is not None and eqx.is_inexact_array(o)) else 0.0,
            out,
            grad_obj,
            is_leaf=lambda x: x is None,
        )
        return sum(jax.tree_util.tree_leaves(pairs))

    if flat.size == 0:
        return jax.tree_util.tree_map(lambda _: None, diff)
    basis = jnp.eye(flat.size, dtype=flat.dtype)
    g_flat = jax.vmap(lambda e: jax.jvp(out_dot_g, (flat,), (e,))[1])(basis)
    return unravel(g_flat)  # None on every leaf that is not differentiated


def _run(fn, model, waveform, cycles, ts, config, max_steps):
    """Call a jitted solve, choosing how it is differentiated (see SolverConfig)."""
    kind = _ad_kind(model, waveform, ts)
    config = with_folds(config, model, waveform)  # concrete exact exponents: compiled in
    cfg = resolve_adjoint(config)
    if kind == "reverse" and config.adjoint is None:
        return _reverse_via_forward((model, waveform), fn, ts, cycles, cfg, max_steps)
    return fn(model, waveform, cycles, ts, cfg, max_steps)


def _solve_checked(fn, model, waveform, cycles, ts, config, field: str):
    """:func:`_run` with the config's step budget, its failure turned into the clear
    error of :func:`_check` on the trajectory's measured coordinate `field`."""
    traj = _run(
        fn, model, waveform, int(cycles), ts, config, step_budget(waveform, int(cycles), config)
    )
    checked = _check(traj.result, traj.num_steps, cycles, getattr(traj, field))
    return eqx.tree_at(lambda tr: getattr(tr, field), traj, checked)


def _validate_call(waveform, cycles):
    require_x64()
    if not isinstance(waveform, AbstractWaveform):
        raise TypeError(
            f"waveform must be an idm_jax waveform (waveforms.ellipse(), ...), got "
            f"{type(waveform).__name__}"
        )
    if isinstance(cycles, bool) or not isinstance(cycles, (int, np.integer)) or cycles < 1:
        raise ValueError(f"cycles must be a positive integer, got {cycles!r}")


def simulate(
    params: IDMParams | IDM | None,
    waveform: AbstractWaveform,
    cycles: int = 1,
    *,
    ts=None,
    dt_save=None,
    n_per_cycle: int = 100,
    config: SolverConfig = DEFAULT_SOLVER,
) -> Trajectory:
    """Simulate the stepping IDM driven by `waveform` for `cycles` periods.

    **Arguments:**

    - `params`: :class:`IDMParams` (or an :class:`IDM` with effects); None = defaults.
    - `waveform`: e.g. ``waveforms.ellipse()``; `cycles`: number of periods (static).
    - `ts`: physical times [s] to save at, or `dt_save` [s], or `n_per_cycle` samples
      per period (default 100).
    - `config`: :class:`SolverConfig` (solver, tolerances, step budget, adjoint).

    **Returns:** a :class:`Trajectory` (attributes `t`, `V`, `x1`, ..., `F_f`, `F_p`).
    Differentiable in every parameter and waveform leaf; works under `jax.vmap`.
    Raises :class:`SimulationError` with the fix when the solver fails.
    """
    _validate_call(waveform, cycles)
    model = _as_model(params, IDM)
    ts = _save_times(waveform, cycles, ts, dt_save, n_per_cycle)
    return _solve_checked(_simulate_jit, model, waveform, cycles, ts, config, "x1")


def simulate_final(
    params: IDMParams | IDM | None,
    waveform: AbstractWaveform,
    cycles: int = 1,
    *,
    config: SolverConfig = DEFAULT_SOLVER,
) -> Trajectory:
    """Simulate like :func:`simulate`, but keep only the initial and the final state.

    The cheapest way to get the net displacement of a long drive: no per-step saving,
    and memory that does not grow with `cycles` (a 10 000-cycle solve holds two
    samples). Returns a :class:`Trajectory` with two samples, at t = 0 and at the end.
    """
    _validate_call(waveform, cycles)
    model = _as_model(params, IDM)
    return _solve_checked(_simulate_final_jit, model, waveform, cycles, None, config, "x1")


def simulate_fixed_body(
    params: IDMParams | FixedBody | None,
    waveform: AbstractWaveform,
    cycles: int = 1,
    *,
    ts=None,
    dt_save=None,
    n_per_cycle: int = 100,
    config: SolverConfig = DEFAULT_SOLVER,
) -> FixedBodyTrajectory:
    """Simulate the fixed-body identification rig (eq. 6); see :func:`simulate`."""
    _validate_call(waveform, cycles)
    model = _as_model(params, FixedBody)
    ts = _save_times(waveform, cycles, ts, dt_save, n_per_cycle)
    return _solve_checked(_simulate_fixed_jit, model, waveform, cycles, ts, config, "xp")
