"""`fit` and `fit_batch`: least squares of a model's free parameters to recordings."""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._fold import common_folds
from ..io import Recording
from ._problem import FAILED_PREDICTION, RESIDUAL_SCALE, build_problem
from ._progress import Progress
from ._solve import (
    MAX_STEPS_CODE,
    check_solver,
    compile_batch,
    default_solver,
    result_message,
    solve_batch,
    stack,
)
from ._specs import FitError, from_idm, start_vector
from ._stats import determined, noise_floor, uncertainty

#: FitResult.status values
CONVERGED = "converged"  # the solver's own convergence test passed
AT_NOISE = "at_noise_floor"  # stopped: the residual reached the given noise floor
MAX_STEPS = "max_steps"  # the step limit came first
SOLVER_FAILED = "solver_failed"  # the least-squares solver failed (non-finite step, ...)
ODE_FAILED = "ode_failed"  # the ODE solves failed at the optimum (non-physical values)


@dataclasses.dataclass
class FitResult:
    """The outcome of :func:`fit` (all quantities in SI units).

    `values`/`stderr` map each free name to its fitted value and standard error;
    `corr` is their correlation matrix (order `names`); `rmse` per recording [m] over
    its fitted samples; `noise` per recording [m] (:func:`noise_floor` of its
    residual); `jacobian` d(prediction)/d(parameter) in physical units (n x k) over
    the fitted samples; `cost` the sum of squared residuals [m^2]; `status` one of
    ``converged``, ``at_noise_floor``, ``max_steps``, ``solver_failed``, ``ode_failed``;
    `success` is True for the first two; `determined` the names whose standard error is
    below 10 % of their magnitude; `warnings` say what the data cannot determine.
    """

    model: Any
    values: dict[str, float]
    stderr: dict[str, float]
    corr: np.ndarray
    names: tuple[str, ...]
    rmse: dict[str, float]
    rmse_total: float
    residuals: dict[str, np.ndarray]
    predictions: dict[str, np.ndarray]
    jacobian: np.ndarray
    cost: float
    n_data: int
    n_iter: int
    success: bool
    warnings: list[str]
    cov: np.ndarray | None = None
    time_s: float = float("nan")
    start: dict[str, float] = dataclasses.field(default_factory=dict)
    status: str = CONVERGED
    noise: dict[str, float] = dataclasses.field(default_factory=dict)
    determined: list[str] = dataclasses.field(default_factory=list)

    def summary(self) -> str:
        lines = [
            f"fit of {len(self.names)} parameter(s) to {self.n_data} samples: "
            f"rmse {self.rmse_total:.4g} m, {self.n_iter} steps, {self.status}"
        ]
        for n in self.names:
            v, s = self.values[n], self.stderr[n]
            rel = abs(s / v) * 100 if v != 0 else float("inf")
            lines.append(f"  {n:>24s} = {v: .6g} +- {s:.3g} ({rel:.2g} %)")
        lines += [f"  warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def _result(
    model, problem, recordings, specs, y, n_iter, code, r, J, t_el, y0, at_floor=False
) -> FitResult:
    names = tuple(s.name for s in specs)
    y = np.asarray(y)
    values = {s.name: float(s.from_y(y[i])) for i, s in enumerate(specs)}
    start = {s.name: float(s.from_y(y0[i])) for i, s in enumerate(specs)}
    w_all = np.concatenate([np.asarray(w) for w in problem.sample_weights])
    r_all = np.asarray(r) * RESIDUAL_SCALE
    J_all = np.asarray(J) * RESIDUAL_SCALE
    fitted = w_all > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        r_unw = np.where(fitted, r_all / np.where(fitted, w_all, 1.0), r_all)
    dv = np.array([s.dvalue_dy(values[s.name]) for s in specs])
    finite = bool(np.all(np.isfinite(y)) and np.all(np.isfinite(J_all)) and np.all(dv != 0))
    if finite:
        J_phys = J_all[fitted] / dv[None, :]
        stderr, corr, cov, warn = uncertainty(J_phys, r_all[fitted], values, specs, names)
    else:  # a diverged solve: no statistics to report
        J_phys = np.full((int(fitted.sum()), len(specs)), np.nan)
        stderr = {n: float("inf") for n in names}
        corr, cov = np.full((len(specs),) * 2, np.nan), None
        warn = ["the parameters or the Jacobian became non-finite: the fit diverged"]
    res, prd, rmse, noise = {}, {}, {}, {}
    i = 0
    for rec, x in zip(recordings, problem.data):
        m = len(rec)
        ri, fi = r_unw[i : i + m], fitted[i : i + m]
        res[rec.name] = ri
        prd[rec.name] = ri + np.asarray(x)
        rmse[rec.name] = float(np.sqrt(np.mean(ri[fi] ** 2))) if fi.any() else float("nan")
        noise[rec.name] = noise_floor([ri[fi]]) if fi.any() else float("nan")
        i += m
    code = int(code)
    status = (
        AT_NOISE
        if at_floor
        else CONVERGED
        if code == 0
        else MAX_STEPS
        if code == MAX_STEPS_CODE
        else SOLVER_FAILED
    )
    if not finite:
        status = SOLVER_FAILED
    if status == MAX_STEPS:
        warn.insert(
            0,
            f"the least-squares solver did not converge in {n_iter} steps: raise "
            f"max_steps or start closer",
        )
    elif status == SOLVER_FAILED:
        warn.insert(
            0, f"the least-squares solver failed after {n_iter} steps ({result_message(code)})"
        )
    if not np.all(np.isfinite(r_all)) or np.any(np.abs(r_unw) >= FAILED_PREDICTION * 0.999):
        warn.append(
            "the ODE solver failed for some samples at the optimum (non-physical "
            "parameters?); the fit is not trustworthy"
        )
        status = ODE_FAILED
    if all(k in ("fixed_body", "quasi_static") for k in problem.recording_kinds) and any(
        not e.acts_on_fixed_body for e in problem.model.effects
    ):
        warn.append("effects of the main body or the track are ignored for fixed_body recordings")
    fitted_model = problem.to_model(jnp.asarray(y))
    r_fit = r_all[fitted]
    return FitResult(
        model=from_idm(fitted_model, model),
        values=values,
        stderr=stderr,
        corr=corr,
        names=names,
        rmse=rmse,
        rmse_total=float(np.sqrt(np.mean(r_fit**2))),
        residuals=res,
        predictions=prd,
        jacobian=J_phys,
        cost=float(np.sum(r_fit**2)),
        n_data=int(r_fit.size),
        n_iter=int(n_iter),
        success=status in (CONVERGED, AT_NOISE),
        warnings=warn,
        cov=cov,
        time_s=t_el,
        start=start,
        status=status,
        noise=noise,
        determined=determined(values, stderr, specs),
    )


def _solver_of(rtol, atol, solver):
    return check_solver(solver) if solver is not None else default_solver(rtol, atol)


def fit(
    model,
    recordings,
    free,
    *,
    config=None,
    max_steps: int = 50,
    rtol: float = 1e-8,
    progress: bool = False,
    throw: bool = True,
    start=None,
    atol: float | None = None,
    solver=None,
    drive: str = "auto",
    weights=None,
    floor=None,
    chi2_tol: float | None = None,
    decrement_tol: float | None = None,
) -> FitResult:
    """Fit the free parameters of `model` to `recordings` by least squares.

    **Arguments:**

    - `model`: :class:`IDMParams`, :class:`IDM` (with effects) or :class:`FixedBody`;
      its values are the start and the fixed constants.
    - `recordings`: list of :class:`idm_jax.io.Recording` ('stepping' recordings compare
      the simulated sensor reading, 'fixed_body' ones the PE end `x_p`).
    - `free`: names to fit: parameter symbols or ``"EFFECTNAME.FIELD"``.
    - `config`: :class:`SolverConfig` for the ODE solves (default :data:`FIT_SOLVER`).
    - `max_steps`, `rtol`, `atol`: step limit and tolerances of the default
      Levenberg-Marquardt solver (`atol` defaults to `rtol`): it stops when an accepted
      step changes every transformed parameter by less than ``atol + rtol |y|`` and
      every residual (in micrometres) by less than ``atol + rtol |r|``.
    - `solver`: another optimistix least-squares solver (then `rtol`/`atol` are its own),
      e.g. ``optimistix.Dogleg(rtol=1e-8, atol=1e-4)``.
    - `drive`: how the recordings' commands reach the PE
      (:meth:`idm_jax.io.Recording.waveform`: ``auto``, ``drive``, ``held``, ``linear``).
    - `weights`: optional dict recording name -> per-sample weights (0 = simulated, not
      fitted: a validation window).
    - `floor`: optional RMS residual [m] at which the fit stops as converged (the
      measurement noise: steps below it only shrink the trust region).
    - `chi2_tol`, `decrement_tol`: optional statistical stop, as in :func:`fit_batch`
      (an accepted step gains less than `chi2_tol` residual variances, gated on the
      Gauss-Newton decrement being below `decrement_tol` of them).
    - `progress`: print the steps on stderr (a bar on a terminal, lines in a log).
    - `throw`: raise :class:`FitError` when the fit fails outright (the ODE solver fails
      at the optimum); a fit that only hits `max_steps` says so in `status`.
    - `start`: optional start values (dict name -> value) overriding the model's.

    **Returns:** a :class:`FitResult`.
    """
    out = fit_batch(
        model,
        [recordings],
        free,
        starts=None if start is None else [start],
        config=config,
        max_steps=max_steps,
        rtol=rtol,
        progress=progress,
        atol=atol,
        solver=solver,
        drive=drive,
        weights=None if weights is None else [weights],
        floor=None if floor is None else [floor],
        label="fit",
        chi2_tol=chi2_tol,
        decrement_tol=decrement_tol,
    )[0]
    if throw and (out.status == ODE_FAILED or not np.isfinite(out.rmse_total)):
        raise FitError("the fit failed: " + "; ".join(out.warnings))
    return out


def fit_batch(
    model,
    recording_lists,
    free,
    *,
    starts=None,
    config=None,
    max_steps: int = 50,
    rtol: float = 1e-8,
    progress: bool = False,
    throw: bool = False,
    mesh=None,
    atol: float | None = None,
    solver=None,
    drive: str = "auto",
    weights=None,
    floor=None,
    models=None,
    stretch=None,
    until: str = "all",
    chi2_tol: float | None = None,
    label: str | None = None,
    compile_only: bool = False,
    decrement_tol: float | None = None,
) -> list[FitResult]:
    """Fit many independent problems in ONE vmapped, compiled solver loop.

    `recording_lists` is a list of B recording lists (one per fit), each with the same
    structure: the same number of recordings, experiments, sample counts and drive type
    (data, sample times and drive parameters may differ). `starts` optionally gives B
    start points (dicts name -> value, or a (B, k) array of physical values); `models`
    optionally B models (other fixed constants per fit; default `model` for all).
    `weights`/`floor` as in :func:`fit`, one per fit. `stretch` (k values, optional)
    preconditions the solver: it steps in y / stretch, y the transformed parameters (a
    Levenberg-Marquardt damping that is isotropic in that variable; give each parameter
    the inverse of its Jacobian column's norm to make the damping Marquardt's). Every
    lane runs its own solver
    state; the loop stops when every lane has stopped. The batch is split over `mesh`
    (default: every device JAX sees).

    **Returns:** a list of B :class:`FitResult` (in order); `time_s` of each is the wall
    time of the whole batch. ``until="best"`` (for a multi-start) stops the loop once the
    lowest-residual lane has converged. `chi2_tol` adds a statistical stopping test (an
    accepted step gains less than `chi2_tol` times the residual variance:
    :func:`idm_jax.fit._solve.solve_batch`), `decrement_tol` gates it on the
    Gauss-Newton decrement (the step's gain is small *and* the linearised optimum is
    within $\\sqrt{\\text{decrement\\_tol}}$ standard errors). ``compile_only=True``
    compiles the batch's programs without solving and returns ``[]`` (a later fit of
    the same structure and solver then starts at once).
    """
    recording_lists = [[rl] if isinstance(rl, Recording) else list(rl) for rl in recording_lists]
    if not recording_lists:
        raise FitError("fit_batch needs at least one recording list")
    B = len(recording_lists)
    models = [model] * B if models is None else list(models)
    if len(models) != B:
        raise FitError(f"models has {len(models)} entries for {B} fits")
    weights = [None] * B if weights is None else list(weights)
    built = [
        build_problem(m, rl, free, config, drive=drive, weights=w)
        for m, rl, w in zip(models, recording_lists, weights)
    ]
    p0 = built[0][0]
    shapes0 = [x.shape for x in p0.xs]
    for b, (p, _, _, _) in enumerate(built):
        if (
            p.kinds != p0.kinds
            or p.cycles != p0.cycles
            or p.specs != p0.specs
            or p.order != p0.order
            or [x.shape for x in p.xs] != shapes0
            or _structure(p.waveforms) != _structure(p0.waveforms)
            or _structure(p.model) != _structure(p0.model)
        ):
            raise FitError(
                f"fit_batch: fit {b} differs in structure from fit 0 (number of "
                f"recordings, experiments, sample counts, drive type, cycles or effects "
                f"must match); fit it separately with fit()"
            )
    ms = tuple(max(b[0].max_steps[i] for b in built) for i in range(len(p0.max_steps)))
    # one compiled program for every fit: the exact exponents they all share
    cfg = dataclasses.replace(p0.config, fold=common_folds([b[0].config for b in built]))
    problems = [dataclasses.replace(b[0], max_steps=ms, config=cfg) for b in built]
    if stretch is not None:
        st = jnp.asarray(stretch, dtype=float)
        if st.shape != (len(p0.specs),) or not bool(jnp.all(st > 0)):
            raise FitError(f"stretch must hold {len(p0.specs)} positive values")
        problems = [dataclasses.replace(p, stretch=st) for p in problems]
    Y0 = _starts(built, starts)
    fl = None
    if floor is not None:
        if len(floor) != B:
            raise FitError(f"floor has {len(floor)} entries for {B} fits")
        fl = np.array(
            [(float(f) / RESIDUAL_SCALE) ** 2 * p.n_fitted for f, p in zip(floor, problems)]
        )
    batched = stack(problems)
    t0 = time.perf_counter()
    solver = _solver_of(rtol, atol, solver)
    if compile_only:
        compile_batch(Y0, batched, solver)
        return []
    name = label or (f"fit_batch ({B} fits)" if B > 1 else "fit")
    with Progress(name, max_steps, enabled=progress) as bar:
        out = solve_batch(
            Y0,
            batched,
            solver,
            max_steps=int(max_steps),
            floor=fl,
            progress=bar,
            mesh=mesh,
            until=until,
            chi2_tol=chi2_tol,
            decrement_tol=decrement_tol,
        )
    t_el = time.perf_counter() - t0
    results = []
    for b, (p, _, rl, specs) in enumerate(built):
        res = _result(
            models[b],
            problems[b],
            rl,
            specs,
            out.y[b],
            int(out.n_steps[b]),
            out.code[b],
            out.r[b],
            out.J[b],
            t_el,
            np.asarray(Y0[b]),
            at_floor=bool(out.stopped_at_floor[b]),
        )
        if throw and not res.success:
            raise FitError(f"fit {b} of the batch failed: " + "; ".join(res.warnings))
        results.append(res)
    return results


def _structure(tree):
    arrays, static = eqx.partition(tree, eqx.is_array)
    return jax.tree.structure(arrays), static


def _starts(built, starts):
    if starts is None:
        return jnp.stack([b[1] for b in built])
    if isinstance(starts, (list, tuple)) and starts and isinstance(starts[0], dict):
        if len(starts) != len(built):
            raise FitError(f"starts has {len(starts)} entries for {len(built)} fits")
        return jnp.stack([start_vector(b[3], b[1], s) for b, s in zip(built, starts)])
    S = np.asarray(starts, dtype=float)
    if S.shape != (len(built), len(built[0][3])):
        raise FitError(f"starts must be ({len(built)}, {len(built[0][3])}), got {S.shape}")
    return jnp.stack([start_vector(b[3], b[1], s) for b, s in zip(built, S)])
