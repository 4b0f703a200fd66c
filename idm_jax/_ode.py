"""The one ``diffrax.diffeqsolve`` set-up of the package: :func:`solve_scaled`.

Every integration of a drive — :func:`idm_jax.simulate` and the rig's
:func:`idm_jax.simulate_fixed_body` (:mod:`idm_jax._simulate`), the design objective's
period-boundary positions (:mod:`idm_jax.design`) and the compensator's hysteresis
state (:mod:`idm_jax.compensator`) — solves in the drive's phase time, on the state
divided by its typical magnitude (so one tolerance pair means the same thing for every
component), with the :class:`SolverConfig`'s solver and a PID controller that steps onto
the waveform's corners (:func:`idm_jax._clip.corner_clip`), never raising inside the
solve (``throw=False``: each caller turns ``result`` into its own error). With the
default solver and forward-mode adjoint the steps run in :func:`idm_jax._loop.integrate`
(diffrax's steps, saved between them); diffrax's own solvers (the fits' Tsit5) and an
explicit reverse-mode adjoint go through ``diffrax.diffeqsolve``.
"""

from __future__ import annotations

import diffrax
import equinox as eqx

from ._clip import corner_clip
from ._fold import fold_args
from ._loop import integrate
from ._unrolled import UnrolledDopri8, _UnrolledRK
from .waveforms import AbstractWaveform


class SolverConfig(eqx.Module):
    """Solver, tolerances (on the scaled state) and step budget for a simulation."""

    # The default: Dormand-Prince 8 with its stages unrolled (idm_jax._unrolled) at
    # rtol = atol = 1e-6 with PI control (0.4, 0.3), chosen by
    # benchmarks/choose_default.py: of the configurations that hold x1 within 1 nm of a
    # tight reference after 100 cycles on all sixteen checks (ellipse and triangle,
    # forward and backward, with and without hysteresis, at 100 V and 30 V; worst
    # 0.33 nm) and keep jax.grad within the gradient tests' tolerances, the one with the
    # fewest steps: 367 per cycle against diffrax.Tsit5's 1429 at 1e-8, for 1-2 s more
    # on a first 100-cycle call. Fits keep Tsit5 (FIT_SOLVER, IDENTIFY_CONFIG): a first
    # fit with this solver takes longer, its Jacobian programs compiling longer than it
    # saves (benchmarks/fit_solver_cost.py).
    solver: diffrax.AbstractSolver = UnrolledDopri8()
    rtol: float = 1e-6
    atol: float = 1e-6
    max_steps_per_ms: int = eqx.field(static=True, default=2000)
    max_steps: int | None = eqx.field(static=True, default=None)
    # None = automatic: diffrax.ForwardMode (a plain while loop: the fastest primal, and
    # exact forward-mode sensitivities for jvp/jacfwd/Levenberg-Marquardt); under
    # jax.grad/vjp the reverse-mode rule is assembled from forward-mode sensitivities
    # (`idm_jax._simulate._reverse_via_forward`). diffrax's reverse-mode adjoints are NOT
    # used by default: with diffrax 0.7.2, Tsit5 and a PID controller,
    # RecursiveCheckpointAdjoint gradients of this model disagree with forward mode and
    # with finite differences (d x1/d t_r after one triangle cycle: wrong sign at rtol
    # 1e-8, 40 % off at 1e-10) and change with the checkpoint layout; storing every step
    # fixes them, which points at the recomputation of recursive checkpointing. Related
    # upstream report, open: patrick-kidger/diffrax#499 ("Incorrect gradient in toy
    # adaptive ODE"). Reproducer: scripts/diffrax_adaptive_grad.py;
    # tests/test_upstream_diffrax.py's xfail test passes once upstream is fixed, and then
    # this workaround can go. Set an adjoint explicitly to override.
    adjoint: diffrax.AbstractAdjoint | None = None
    # PID step-size control (diffrax.PIDController's coefficients; pure integral control
    # is pcoeff = 0, icoeff = 1)
    pcoeff: float = 0.4
    icoeff: float = 0.3
    dtmax: float | None = None  # largest step, in phase time (cycles for a superellipse)
    # structural constants compiled into the solve ((name, value) pairs: the drive's p
    # = 1 or 2, the friction exponent n = 1): set by the entry points from concrete
    # values (idm_jax._fold.with_folds), not by hand
    fold: tuple = eqx.field(static=True, default=())

    def controller(self, waveform: AbstractWaveform, cycles: int):
        """The step-size controller: PID on the scaled state, stepping onto the corners."""
        # diffrax.ClipStepSizeController(jump_ts=...) takes the same steps, but compares
        # every corner after every step (idm_jax._clip): O(cycles) per step
        pid = diffrax.PIDController(
            rtol=self.rtol, atol=self.atol, pcoeff=self.pcoeff, icoeff=self.icoeff, dtmax=self.dtmax
        )
        return corner_clip(pid, waveform, cycles)


DEFAULT_SOLVER = SolverConfig()
#: diffrax's Tsit5 at rtol = atol = 1e-8, integral control: x1 within 0.07 nm of the
#: tight reference after 100 cycles on the sixteen checks, in ~4x the default's steps.
#: Its programs compile fastest: the fits' base (FIT_SOLVER).
TSIT5_SOLVER = SolverConfig(solver=diffrax.Tsit5(), rtol=1e-8, atol=1e-8, pcoeff=0.0, icoeff=1.0)
# diffrax's Tsit5 at 1e-6, PI control: x1 after 10 cycles within 0.5 nm of the scipy
# references for alpha = 0 and 0.1 (ellipse/triangle, forward/backward), 1.3-2.2 nm on
# the literal alpha = 10 runs (94-141 um of travel); a short compile, for the many small
# solves of the waveform designer's inner loop.
FAST_SOLVER = SolverConfig(solver=diffrax.Tsit5(), rtol=1e-6, atol=1e-6, pcoeff=0.4, icoeff=0.3)


def model_rates(fold: tuple = ()):
    """``rates(tau, y, (model, waveform))``: a model's (:class:`idm_jax.IDM`,
    :class:`idm_jax.FixedBody`) state rates in phase time under the waveform's drive,
    with the exact exponents in `fold` compiled in (:func:`idm_jax._fold.fold_args`)."""

    def rates(tau, y, args):
        m, w = fold_args(fold, *args)
        return m.rates(tau, y, w.drive(tau))

    return rates


def solve_scaled(
    rates,
    y0,
    scale,
    config: SolverConfig,
    waveform: AbstractWaveform,
    cycles: int,
    *,
    t1,
    max_steps: int,
    t0=0.0,
    ts=None,
    args=None,
):
    """Integrate ``dy/dtau = rates(tau, y, args)`` from `t0` to `t1` (phase time).

    The solver sees ``y / scale``; `config` gives the solver, the PID controller
    stepping onto the corners of `waveform` over `cycles` periods, and the adjoint
    (``None``: :class:`diffrax.ForwardMode`, see :class:`SolverConfig`; with a solver
    that forms a compact dense output, the loop is :func:`idm_jax._loop.integrate`).
    Saves at the phase times `ts`, or at `t0` and `t1` only when `ts` is None (memory
    independent of the length). Does not raise.

    **Returns:** ``(ys, num_steps, result)``, `ys` in the units of `y0`.
    """

    def field(tau, u, a):
        return rates(tau, u * scale, a) / scale

    term = diffrax.ODETerm(field)
    controller = config.controller(waveform, cycles)
    forward = config.adjoint is None or isinstance(config.adjoint, diffrax.ForwardMode)
    # the package's loop for the solvers that form a compact dense output in the step
    # (UnrolledDopri8: the default); with diffrax's solvers, whose dense output is the
    # stacked stages, diffeqsolve's own loop is the faster one under jacfwd (the fits'
    # Tsit5: an 11-parameter Jacobian 52-73 ms against 75-86 ms in the package's loop)
    if forward and isinstance(config.solver, _UnrolledRK) and config.solver.compact_dense:
        ys, num_steps, result = integrate(
            term, config.solver, controller, t0, t1, y0 / scale, args, ts=ts, max_steps=max_steps
        )
        return ys * scale, num_steps, result
    saveat = diffrax.SaveAt(t0=True, t1=True) if ts is None else diffrax.SaveAt(ts=ts)
    sol = diffrax.diffeqsolve(
        term,
        config.solver,
        t0=t0,
        t1=t1,
        dt0=None,
        y0=y0 / scale,
        args=args,
        saveat=saveat,
        stepsize_controller=controller,
        max_steps=max_steps,
        adjoint=diffrax.ForwardMode() if config.adjoint is None else config.adjoint,
        throw=False,
    )
    return sol.ys * scale, sol.stats["num_steps"], sol.result
