r"""Solve a fitting problem with an optimistix least-squares solver, stepped from the host.

The solver (Levenberg-Marquardt by default; any `optimistix.AbstractLeastSquaresSolver`)
is driven the way `optimistix.least_squares` drives it — ``init``, then ``step`` and
``terminate`` until it stops — but the loop runs on the host around two compiled
programs (one step, one start), so that

- progress (accepted steps, residual) is printed between steps, not from a callback
  inside the compiled code, and the programs stay cacheable by JAX's persistent
  compilation cache;
- a fit can also stop when its residual has reached a floor that the caller knows
  (the measurement noise): the last steps of a Levenberg-Marquardt run at the noise
  floor only shrink its trust region;
- a batch of fits is the same loop with every array carrying a leading batch axis (one
  vmapped step for all lanes; a lane that has stopped is frozen).

The programs are compiled once per problem *structure* and solver (cached here): a
second fit of the same shape, with other data and other start values, reuses them.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .._sharding import _pad, batch_mesh, shard_batch
from ._problem import AbstractProblem, Subspace, residual, value_and_jacobian
from ._progress import Progress
from ._specs import FitError

_TAGS: frozenset = frozenset()


def default_solver(rtol: float = 1e-8, atol: float | None = None):
    """Levenberg-Marquardt with `rtol`, `atol` (`atol` defaults to `rtol`)."""
    return optx.LevenbergMarquardt(rtol=float(rtol), atol=float(rtol if atol is None else atol))


def check_solver(solver):
    if not isinstance(solver, optx.AbstractLeastSquaresSolver):
        raise FitError(
            f"solver must be an optimistix least-squares solver (e.g. "
            f"optimistix.Dogleg(rtol=1e-8, atol=1e-4)), got "
            f"{type(solver).__name__}"
        )
    return solver


def _fn(u, problem):
    """The residual in the solver's variable u = y / stretch."""
    return residual(u * problem.stretch, problem), None


def _init(solver, y0, problem):
    f_struct = jax.ShapeDtypeStruct((problem.n_data,), y0.dtype)
    state = solver.init(_fn, y0, problem, {}, f_struct, None, _TAGS)
    term, result = solver.terminate(_fn, y0, problem, {}, state, _TAGS)
    return state, term, result


class _Holder:
    """An identity-hashed box for the static part of a solver state (holds jaxprs)."""

    def __init__(self, value):
        self.value = value


_STATIC_CACHE: dict = {}


def _static_state(solver, y0, problem) -> _Holder:
    """The static part of the solver's state, traced once per structure and reused."""
    arrays, static = eqx.partition(problem, eqx.is_array)
    key = (
        static,
        solver,
        tuple((a.shape, a.dtype) for a in jax.tree.leaves(arrays)),
        y0.shape[-1:],
    )
    if key not in _STATIC_CACHE:
        shapes = eqx.filter_eval_shape(_init, solver, y0, problem)[0]
        _, st = eqx.partition(shapes, lambda x: isinstance(x, jax.ShapeDtypeStruct))
        _STATIC_CACHE[key] = _Holder(st)
    return _STATIC_CACHE[key]


def _lane_init(y0, problem, solver):
    state, term, result = _init(solver, y0, problem)
    return eqx.filter(state, eqx.is_array), term, result


def _lane_step(y, dyn, problem, solver, holder):
    state = eqx.combine(dyn, holder.value)
    y_new, state_new, _ = solver.step(_fn, y, problem, {}, state, _TAGS)
    term, result = solver.terminate(_fn, y, problem, {}, state_new, _TAGS)
    result = optx.RESULTS.where(jnp.all(jnp.isfinite(y_new)), result, optx.RESULTS.nonfinite)
    accepted, cost = _state_progress(state_new)
    return y_new, eqx.filter(state_new, eqx.is_array), term, result, accepted, cost


def _state_progress(state):
    """(accepted steps, sum of squared residuals) of a Gauss-Newton-family state."""
    f_info = getattr(state, "f_info", None)
    res = getattr(f_info, "residual", None)
    cost = jnp.sum(res**2) if res is not None else jnp.asarray(jnp.nan)
    return getattr(state, "num_accepted_steps", jnp.asarray(-1)), cost


def _lane_final(y, problem):
    r, J = value_and_jacobian(problem.residuals, y)
    return r, J


def _lane_final_from_state(dyn, stretch, holder):
    """The residual and Jacobian at the last accepted point, read from a Gauss-Newton-
    family state (its linearisation there holds the Jacobian): no further solve.
    The state's Jacobian is in the solver's variable u = y / stretch."""
    f_info = eqx.combine(dyn, holder.value).f_info
    return f_info.residual, f_info.jac.as_matrix() / stretch


@eqx.filter_jit
def _init_batch(Y0, problems, solver):
    return eqx.filter_vmap(_lane_init, in_axes=(0, 0, None))(Y0, problems, solver)


@eqx.filter_jit
def _step_batch(Y, DYN, problems, done, solver, holder):
    out = eqx.filter_vmap(_lane_step, in_axes=(0, 0, 0, None, None))(
        Y, DYN, problems, solver, holder
    )
    y_new, dyn_new, term, result, accepted, cost = out

    def keep(old, new):
        d = done.reshape(done.shape + (1,) * (new.ndim - 1))
        return jnp.where(d, old, new)

    y_new = keep(Y, y_new)
    dyn_new = jax.tree.map(keep, DYN, dyn_new)
    return y_new, dyn_new, term, result, accepted, cost


@eqx.filter_jit
def _final_batch(Y, problems):
    return eqx.filter_vmap(_lane_final)(Y, problems)


@eqx.filter_jit
def _final_batch_from_state(DYN, stretch, holder):
    return eqx.filter_vmap(_lane_final_from_state, in_axes=(0, 0, None))(DYN, stretch, holder)


@dataclasses.dataclass
class LoopResult:
    """Per lane: final y, steps taken, optimistix result code, residual, Jacobian."""

    y: np.ndarray
    n_steps: np.ndarray
    code: np.ndarray
    r: np.ndarray
    J: np.ndarray
    stopped_at_floor: np.ndarray


def solve_batch(
    Y0,
    problems: AbstractProblem,
    solver,
    *,
    max_steps: int,
    floor=None,
    progress: Progress | None = None,
    mesh=None,
    until: str = "all",
    chi2_tol: float | None = None,
    stall: int = 4,
    decrement_tol: float | None = None,
) -> LoopResult:
    """Run `solver` on a batch of problems (leading axis B on `Y0` and every data leaf).

    `floor` (B,) optional residual sums of squares [um^2] at which a lane stops (its
    noise floor reached: a counted success); `mesh` splits the batch over devices.
    `until`: ``"all"`` runs until every lane has stopped; ``"best"`` (a multi-start)
    stops the batch once the lane with the lowest residual has stopped (the others,
    still above it, are left where they are, with the max-steps code).

    `chi2_tol` (optional) is a statistical convergence test: a lane has converged when
    an accepted step lowers the sum of squares by less than `chi2_tol` times the
    residual variance $SSR/n$ (the parameters then lie within about
    $\\sqrt{\text{chi2\\_tol}}$ standard errors of the optimum along the step), or when
    `stall` steps in a row were rejected after such a small gain.

    `decrement_tol` (optional, a Gauss-Newton-family `solver` with `chi2_tol`) gates
    that test: a lane whose gain is small stops only if its Gauss-Newton decrement
    $r^T J (J^T J)^{+} J^T r$ (the sum of squares the linearised model still removes) is
    below `decrement_tol` residual variances, i.e. the linearised optimum lies within
    $\\sqrt{\\text{decrement\\_tol}}$ standard errors in *every* direction. A small gain
    alone does not mean that: damped or backtracked steps gain little while they
    crawl along a curved valley. A lane that still gains goes on. A lane that stalls
    (rejected steps) above that decrement stops: converged for a trust-region solver
    (Levenberg-Marquardt, Dogleg: after `stall` rejections its steps are short and
    gradient-like, and that none lowers the sum of squares says the decrement left is
    below what the residual resolves, e.g. the ODE solver's error), unconverged (the
    max-steps code) for a line search (its rejected steps were only halved). With the
    gate, a lane also stops, converged, at an accepted point whose decrement is below
    `chi2_tol` or :data:`DECREMENT_RESOLVED` (0.1), whichever is larger: a full
    Gauss-Newton step from there would gain less than that (near an optimum the ODE
    solver's error rejects such steps, and waiting for `stall` rejections costs as many
    solves). And it stops, converged, once its last :data:`TINY_RUN` accepted steps
    together gained less than `chi2_tol` residual variances, whatever its decrement: the
    linearised gain is then not there to be had along any path the steps can follow
    (measured: a parameter the data do not bound, mu_s growing against a shrinking v_s,
    crawled 45 accepted steps at an unchanged RMS residual). A crawl that still gains,
    along a curved valley to its optimum, goes on.
    """
    Y0 = jnp.asarray(Y0, dtype=float) / problems.stretch  # the solver's variable
    B = int(Y0.shape[0])
    mesh = batch_mesh() if mesh is None else mesh
    n_dev = int(mesh.devices.size)
    if n_dev > 1:
        n_pad = -(-B // n_dev) * n_dev
        Y0, problems = _pad((Y0, problems), n_pad)
        Y0, problems = shard_batch((Y0, problems), mesh)
    lane0 = jax.tree.map(lambda x: x[0] if eqx.is_array(x) else x, problems)
    holder = _static_state(solver, Y0[0], lane0)
    n = Y0.shape[0]
    floor_arr = (
        np.full(n, -np.inf)
        if floor is None
        else np.pad(np.asarray(floor, float), (0, n - B), mode="edge")
    )
    if progress is not None:
        progress.note("compiling (first fit of this shape)" if not _seen(holder) else "starting")
    dyn, term, result = _init_batch(Y0, problems, solver)
    Y = Y0
    term = np.asarray(term)
    code = np.asarray(result._value)
    done = term | (code != 0)
    steps = np.zeros(n, dtype=int)
    at_floor = np.zeros(n, dtype=bool)
    last = np.full(n, np.inf)
    acc_prev = np.zeros(n, dtype=int)
    cost_acc = np.full(n, np.inf)  # cost at the last accepted step
    since = np.zeros(n, dtype=int)  # steps since the last accepted one
    # the costs of each lane's last TINY_RUN + 1 accepted points (newest last)
    history = np.full((n, TINY_RUN + 1), np.inf)
    n_data = lane0.n_fitted
    gate = (
        decrement_tol is not None
        and chi2_tol is not None
        and isinstance(solver, optx.AbstractGaussNewton)
    )
    trust_region = gate and isinstance(solver.search, optx.ClassicalTrustRegion)
    stalled = np.zeros(n, dtype=bool)  # stopped by a stall above the decrement gate
    dec_acc = np.full(n, np.inf)  # the decrement at each lane's last accepted point
    k = 0
    while k < max_steps and not done.all():
        if until == "best" and k > 0 and done[int(np.argmin(last))]:
            break
        Y, dyn, term, result, accepted, cost = _step_batch(
            Y, dyn, problems, jnp.asarray(done), solver, holder
        )
        k += 1
        live = ~done
        steps[live] += 1
        term, rcode, cost = np.asarray(term), np.asarray(result._value), np.asarray(cost)
        code = np.where(live, rcode, code)
        last = np.where(live & np.isfinite(cost), cost, last)
        hit = live & (cost <= floor_arr)
        at_floor |= hit
        small = np.zeros(n, dtype=bool)
        if chi2_tol is not None:
            acc = np.asarray(accepted)
            new = live & (acc > acc_prev) & np.isfinite(cost)
            gain = np.where(new, cost_acc - cost, np.inf)
            tiny = new & (gain < chi2_tol * cost / n_data)
            history[new] = np.concatenate([history[new, 1:], cost[new, None]], axis=1)
            flat = new & (history[:, 0] - history[:, -1] < chi2_tol * cost / n_data)
            since = np.where(new, 0, since + 1)
            stuck = live & (since >= stall) & np.isfinite(cost_acc)
            small = tiny | stuck
            cost_acc = np.where(new, cost, cost_acc)
            acc_prev = np.where(live, acc, acc_prev)
            if gate:
                if new.any():  # the linearisation at each newly accepted point
                    dec = _decrements(dyn, problems.stretch, holder, cost_acc, n_data, new)
                    dec_acc = np.where(new, dec, dec_acc)
                small = small | (new & (dec_acc < max(chi2_tol, DECREMENT_RESOLVED)))
                far = small & ~(dec_acc < decrement_tol)
                if not trust_region:
                    stalled |= stuck & far
                small = (small & ~far) | (stuck & far) | flat
        done = done | (live & (term | (rcode != 0))) | hit | small
        if progress is not None:  # the best lane's accepted steps and residual
            i = int(np.argmin(last[:B]))
            acc = int(np.asarray(accepted)[i])
            c = float(last[i])
            progress.step(k, acc, float(np.sqrt(max(c, 0.0) / n_data)) * 1e-6)
    _SEEN.add(id(holder))
    code = np.where(done & ~stalled, np.where(at_floor, 0, code), MAX_STEPS_CODE)
    # a Gauss-Newton-family state holds r and J at its last accepted point (its first
    # step accepts the start, so this needs one step taken)
    if isinstance(solver, optx.AbstractGaussNewton) and k > 0:
        r, J = _final_batch_from_state(dyn, problems.stretch, holder)
    else:
        r, J = _final_batch(Y * problems.stretch, problems)
    Y = Y * problems.stretch
    return LoopResult(
        y=np.asarray(Y)[:B],
        n_steps=steps[:B],
        code=code[:B],
        r=np.asarray(r)[:B],
        J=np.asarray(J)[:B],
        stopped_at_floor=at_floor[:B],
    )


#: A lane stops, converged, at an accepted point whose Gauss-Newton decrement is below
#: this many residual variances (or `chi2_tol`, if larger): the linearised optimum is
#: within 0.3 standard errors in every direction, and a step that would gain less is
#: lost in the ODE solver's error (measured: Armijo steps rejected at decrements of
#: 0.02-0.4 near the optimum of a full-size identification).
DECREMENT_RESOLVED = 0.1
#: A decrement-gated lane stops, converged, once this many accepted steps together
#: gained less than `chi2_tol` residual variances (:func:`solve_batch`).
TINY_RUN = 5
#: Directions whose singular value (unit-norm columns) is below this fraction of the
#: largest are left out of the decrement: they are 1e6 times less determined than the
#: best one (a parameter the data do not see), and no Gauss-Newton step acts on them.
DECREMENT_RCOND = 1e-6


def _decrements(dyn, stretch, holder, cost, n_data, lanes) -> np.ndarray:
    """Per lane of the mask `lanes` (inf elsewhere): the Gauss-Newton decrement at the
    last accepted point, in residual variances cost / n_data (the state's linearisation;
    columns scaled to norm 1)."""
    r, J = _final_batch_from_state(dyn, stretch, holder)
    r, J = np.asarray(r), np.asarray(J)
    out = np.full(r.shape[0], np.inf)
    for b in np.flatnonzero(lanes):
        if not (np.all(np.isfinite(J[b])) and np.isfinite(cost[b]) and cost[b] > 0):
            continue
        norms = np.linalg.norm(J[b], axis=0)
        Jn = J[b][:, norms > 0] / norms[norms > 0]
        U, s, _ = np.linalg.svd(Jn, full_matrices=False)
        U = U[:, s > s.max() * DECREMENT_RCOND] if s.size else U
        out[b] = float(np.sum((U.T @ r[b]) ** 2) / (cost[b] / n_data))
    return out


def compile_batch(Y0, problems: AbstractProblem, solver) -> None:
    """Compile the programs :func:`solve_batch` runs on `problems` with `solver` (the
    start, the step, the last residual and Jacobian) without solving: JAX's in-memory
    cache then holds them for the solve (a warm-up; a no-op on several devices)."""
    if int(batch_mesh().devices.size) > 1:
        return
    Y0 = jnp.asarray(Y0, dtype=float) / problems.stretch
    lane0 = jax.tree.map(lambda x: x[0] if eqx.is_array(x) else x, problems)
    holder = _static_state(solver, Y0[0], lane0)
    dyn, _, _ = _init_batch(Y0, problems, solver)  # no ODE solve in a start
    done = jnp.zeros(Y0.shape[0], dtype=bool)
    _step_batch.lower(Y0, dyn, problems, done, solver, holder).compile()
    if isinstance(solver, optx.AbstractGaussNewton):
        _final_batch_from_state.lower(dyn, problems.stretch, holder).compile()
    else:
        _final_batch.lower(Y0 * problems.stretch, problems).compile()


#: Jacobian column norm of every direction of :func:`solve_along`: optimistix's
#: Levenberg-Marquardt starts at damping 1, i.e. at 1e-3 of each column's curvature.
_COLUMN_NORM = 1e-3**-0.5
#: Steps of :func:`solve_along` between two rescalings of its directions.
RESCALE_EVERY = 10


def solve_along(
    problem: AbstractProblem,
    y,
    directions,
    *,
    max_steps: int,
    rtol: float = 1e-4,
    solver=None,
    progress: Progress | None = None,
    scale_rows: int | None = None,
):
    """Least squares of `problem` along the rows of `directions` (m, N), from `y`.

    Every direction is scaled so that its Jacobian column has norm :data:`_COLUMN_NORM`
    (the largest norm it has had so far, as scipy's ``x_scale="jac"``), and rescaled
    every :data:`RESCALE_EVERY` steps: Levenberg-Marquardt's isotropic damping (it
    starts at 1) then acts like Marquardt's scaled one, at 1e-3 of each column's
    curvature (MLP weights, whose columns are zero until the layer after them moves, and
    log-scaled physical parameters differ by decades in effect). `scale_rows`: take the
    column norms over the first `scale_rows` residual rows only (the data, not a ridge
    penalty after them: a column that only the penalty moves then keeps scale 1, and is
    not pulled to zero in one step). Converged when an accepted step lowers the sum of
    squares by less than `rtol` of it.

    **Returns:** ``(y, r, J, steps)``: the point reached, its residual, the Jacobian
    along the rows of `directions` (m columns, zero for zero rows), the steps taken.
    """
    solver = optx.LevenbergMarquardt(rtol=1e-6, atol=1e-6) if solver is None else solver
    E = jnp.asarray(directions, dtype=float)
    m = int(E.shape[0])
    sub = Subspace(
        inner=problem, origin=jnp.asarray(y, dtype=float), directions=E, stretch=jnp.ones(m)
    )
    batch = stack([sub])
    z = np.zeros((1, m))
    out = solve_batch(jnp.asarray(z), batch, solver, max_steps=1)
    c_max, steps = np.zeros(m), 1
    while True:
        c_max = np.maximum(c_max, np.nan_to_num(np.linalg.norm(out.J[0][:scale_rows], axis=0)))
        stretch = np.where(c_max > 0, _COLUMN_NORM / np.where(c_max > 0, c_max, 1.0), 1.0)
        batch = eqx.tree_at(lambda b: b.stretch, batch, jnp.asarray(stretch)[None])
        out = solve_batch(
            jnp.asarray(z),
            batch,
            solver,
            max_steps=min(RESCALE_EVERY, max_steps - steps),
            chi2_tol=rtol * problem.n_fitted,
            stall=8,
            progress=progress,
        )
        z, steps = out.y, steps + int(out.n_steps[0])
        if int(out.code[0]) != MAX_STEPS_CODE or steps >= max_steps:
            break
    return sub.point(jnp.asarray(z[0])), out.r[0], out.J[0], steps


_SEEN: set = set()
MAX_STEPS_CODE = int(optx.RESULTS.nonlinear_max_steps_reached._value)


def _seen(holder) -> bool:
    return id(holder) in _SEEN


def stack(trees):
    """Stack pytrees of the same structure along a new leading axis."""
    return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)


def result_message(code: int) -> str:
    table = getattr(optx.RESULTS, "_index_to_message", None)
    try:
        return str(table[code]) if table is not None else f"result code {code}"
    except (KeyError, IndexError, TypeError):
        return f"result code {code}"
