r"""The default solver's step loop: diffrax's steps, saved between them.

``diffrax.diffeqsolve(..., saveat=SaveAt(ts=...))`` runs, after every step, an inner
loop that interpolates and writes the save times that step covered. On a CPU that write
is what costs: on the IDM (unrolled Dopri8, 367 steps and 100 samples per cycle) a
solve saved at ``ts`` took 1.7x the time of the same solve saved at its end only, even
with one sample per cycle, and a masked write of the state alone into the output buffer
costs as much. :func:`integrate` takes the same steps but writes only once per sample:

- a ``lax.scan`` over the save times, whose body runs the step loop (a
  ``lax.while_loop``) until the accepted steps reach the next save time, then
  evaluates the last accepted step's dense output there;
- the loop carries the interval and dense information of the step it tried last (for
  :class:`idm_jax.UnrolledDopri8` the coefficients of its interpolant). No selection is
  needed: the step loop stops at the step that carried it past the save time, and
  only an accepted step moves it, so that step is the last accepted one (a loop that
  stops early, on the step limit or a failure, leaves the sample unsaved).

The steps are diffrax's: the solver's ``init``/``step``, the controller's
``init``/``adapt_step_size``, and diffeqsolve's bookkeeping (a NaN error estimate
rejects the step, the last step is clipped onto ``t1``, the first unsuccessful result
is kept, ``max_steps`` bounds the number of steps), so the solution is diffrax's to
rounding (``tests/test_loop.py``). Forward in time, one ODE term, no events; meant for
forward-mode differentiation (jvp, jacfwd, Levenberg-Marquardt). Unsaved samples (a
solve that stopped early) are ``inf``, as in diffrax.

:func:`idm_jax._ode.solve_scaled` runs it for the solvers that form a compact dense
output in the step (:class:`idm_jax.UnrolledDopri8`, the default) under forward mode.
With a solver whose dense output is its stacked stages (diffrax's Tsit5, the fits'
solver) carrying that stack and its tangents from step to step made an 11-parameter
``jacfwd`` slower than diffeqsolve's loop (75-86 against 52-73 ms), so those keep it.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

# diffeqsolve's first step when dt0 is None: diffrax 0.7 wraps the term before its
# controller selects an initial step, and the PID controller's heuristic
# (`_select_initial_step`) returns this constant for any term that is not a bare ODETerm
# (tests/test_loop.py checks that the two loops still take the same steps)
DIFFRAX_DT0 = 0.01


class _State(eqx.Module):
    tprev: jax.Array
    tnext: jax.Array
    y: jax.Array
    solver_state: object
    controller_state: object
    made_jump: jax.Array
    num_steps: jax.Array
    result: diffrax.RESULTS
    # the step tried last: [step_t0, step_t1] and its dense information
    step_t0: jax.Array
    step_t1: jax.Array
    dense: object


def _where(pred, a, b):
    return jax.tree_util.tree_map(lambda u, v: jnp.where(pred, u, v), a, b)


def _okay(result):
    return result == diffrax.RESULTS.successful


def integrate(
    term: diffrax.ODETerm,
    solver: diffrax.AbstractAdaptiveSolver,
    controller: diffrax.AbstractStepSizeController,
    t0,
    t1,
    y0,
    args=None,
    *,
    ts=None,
    max_steps: int,
    dt0=None,
):
    """Integrate ``dy/dt = term.vf(t, y, args)`` from `t0` to `t1`.

    **Arguments:** `solver` and `controller` as for ``diffrax.diffeqsolve``; `ts`
    ascending save times in [`t0`, `t1`] (None: save at `t0` and `t1` only); `max_steps`
    the step limit (static); `dt0` the first step (None: diffeqsolve's choice).

    **Returns:** ``(ys, num_steps, result)``: the states at `ts` (or at `t0` and `t1`)
    stacked on a new first axis, the number of steps tried, a ``diffrax.RESULTS``.
    """
    if isinstance(solver, diffrax.AbstractRungeKutta) and solver.scan_kind is None:
        # as diffrax.ForwardMode does: stages as a plain loop, which jvp can trace
        solver = eqx.tree_at(lambda s: s.scan_kind, solver, "lax", is_leaf=lambda x: x is None)
    t0 = jnp.asarray(t0, dtype=float)
    t1 = jnp.asarray(t1, dtype=float)
    y0 = jnp.asarray(y0, dtype=float)
    order = solver.error_order(term)
    tnext, controller_state = controller.init(
        term, t0, t1, y0, DIFFRAX_DT0 if dt0 is None else dt0, args, solver.func, order
    )
    tnext = jnp.minimum(tnext, t1)
    solver_state = solver.init(term, t0, tnext, y0, args)
    # diffeqsolve rounds a step that ends within 100 ulp of t1 onto t1
    t1_floor = t1
    for _ in range(100):
        t1_floor = eqx.internal.prevbefore(t1_floor)
    dense_struct = eqx.filter_eval_shape(
        solver.step, term, t0, tnext, y0, args, solver_state, jnp.array(False)
    )[2]
    state = _State(
        tprev=t0,
        tnext=tnext,
        y=y0,
        solver_state=solver_state,
        controller_state=controller_state,
        made_jump=jnp.array(False),
        num_steps=jnp.array(0),
        result=diffrax.RESULTS.successful,
        step_t0=t0,
        step_t1=t0,
        dense=jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), dense_struct),
    )

    def step(s: _State) -> _State:
        y1, y_error, dense, solver_state, solver_result = solver.step(
            term, s.tprev, s.tnext, s.y, args, s.solver_state, s.made_jump
        )
        y_error = jnp.where(jnp.isnan(y_error), jnp.inf, y_error)
        keep, tprev, tnext, made_jump, controller_state, controller_result = (
            controller.adapt_step_size(
                s.tprev, s.tnext, s.y, y1, args, y_error, order, s.controller_state
            )
        )
        tprev = jnp.minimum(tprev, t1)
        clip = tnext > t1_floor
        tnext = jnp.where(clip, jnp.where(keep, t1, tprev + 0.5 * (t1 - tprev)), tnext)
        solver_result = diffrax.RESULTS.where(keep, solver_result, diffrax.RESULTS.successful)
        result = diffrax.RESULTS.where(_okay(s.result), solver_result, s.result)
        result = diffrax.RESULTS.where(_okay(result), controller_result, result)
        return _State(
            tprev=tprev,
            tnext=tnext,
            y=jnp.where(keep, y1, s.y),
            solver_state=_where(keep, solver_state, s.solver_state),
            controller_state=controller_state,
            made_jump=jnp.where(keep, made_jump, s.made_jump),
            num_steps=s.num_steps + 1,
            result=result,
            step_t0=s.tprev,
            step_t1=s.tnext,
            dense=dense,
        )

    def run_to(s: _State, t) -> _State:
        def going(s):
            return (s.tprev < t) & (s.num_steps < max_steps) & _okay(s.result)

        return jax.lax.while_loop(going, step, s)

    def finish(s: _State) -> diffrax.RESULTS:
        stopped = (s.tprev < t1) & _okay(s.result)
        return diffrax.RESULTS.where(stopped, diffrax.RESULTS.max_steps_reached, s.result)

    if ts is None:
        s = run_to(state, t1)
        return jnp.stack([y0, s.y]), s.num_steps, finish(s)

    def save(s: _State, t):
        s = run_to(s, t)
        interp = solver.interpolation_cls(t0=s.step_t0, t1=s.step_t1, **s.dense)
        y = jnp.where(t <= t0, y0, interp.evaluate(t))
        return s, jnp.where(s.tprev >= t, y, jnp.inf)

    s, ys = jax.lax.scan(save, state, jnp.asarray(ts, dtype=float))
    s = run_to(s, t1)  # on to t1 after the last save time, as diffeqsolve does
    return ys, s.num_steps, finish(s)
