r"""Identification without start values: staged multi-start least squares.

A least-squares fit of the IDM from one start lands in whatever basin holds that start
(the paper's literal `alpha = 10` leaves every parameter far off). :func:`identify`
needs no start from the user; it covers the physically plausible box of every free
parameter (:data:`SEARCH_BOX`) and stages the search the way the physics allows:

1. **Hysteresis** on the fixed-body recordings (main body screwed down: only `d33`,
   `c_p` and the Bouc-Wen `alpha`, `beta`, `gamma` act). `n_starts` Latin-hypercube
   points of (`alpha`, `beta`, `gamma`) are *screened* by one vmapped simulation each;
   `d33` needs no search: the rig is linear in it ($x_p = d_{33}\,f(t; \alpha, \beta,
   \gamma)$, since $h/d_{33}$ obeys eq. (3) with $d_{33} = 1$), so every start's best
   `d33` is a projection. The best `refine` starts are refined together by one batched
   Levenberg-Marquardt (:func:`idm_jax.fit.fit_batch`).
2. **Friction** on the stepping recordings, the hysteresis held: `n_starts` points of
   (`mu_s`, `mu_k`, `sigma0`, `sigma1`, `sigma2`, `v_s`) screened on the first
   `screen_cycles` periods, the best `refine` refined there, and the best of those
   continued on the whole recordings (a few periods leave the Stribeck curve's valley
   of `mu_k` against `v_s` and `sigma2` so flat that a fit of them converges far from
   the optimum of the full data).
   Without fixed-body recordings the hysteresis joins this stage.
3. **Joint**: every free parameter, every recording, full length, from the best.
4. **Linearity**: the standard errors are checked across the uncertainty of the
   parameters the data do not pin (:mod:`idm_jax._linearity`): a parameter whose
   standard error grows more than twofold within two standard errors of such a one is
   not reported as determined.

How the command reaches the PE is decided by the data too (``drive="auto"``): when the
recordings carry an analytic `drive` object, stage 1 (or the first screen) is run with
the analytic drive and with the `V` column as a DA converter holds it
(:func:`idm_jax.waveforms.held`), and the better one is kept.

Every stage has its own compiled programs (a screen, a solver step); on a CPU a stage's
solves run on about one core, so the programs of the stages after the first compile on
the other one while the first runs (`compile_ahead`, :mod:`idm_jax._ahead`).

The result is honest about convergence: `success` needs the final solver to have
converged *and* every recording's RMS residual within :data:`NOISE_TOLERANCE` times its
noise estimate; otherwise the warnings say which recording the model does not explain.
"""

from __future__ import annotations

import time
from typing import Sequence

import lineax as lx
import numpy as np
import optimistix as optx

from ._ahead import Ahead, Pending
from ._identified import NOISE_TOLERANCE, Identification, Stage, finish, robust
from ._linearity import probe
from ._multistart import (
    SEARCH_BOX,
    draw,
    shorten,
    voltage_scale,
    warm_jobs,
    with_extra,
)
from ._params import PARAMETER_TABLE, IDMParams
from ._rig import rig_form
from ._stage import (
    CHI2_TOL,
    DECREMENT_TOL as DECREMENT_TOL,
    ROUNDS as ROUNDS,
    STAGE_CHI2_TOL,
    _explained as _explained,
    _refit,
    _stage,
)
from .fit import MAX_STEPS, ODE_FAILED, SOLVER_FAILED, FitError, FitResult
from .fit._solve import DECREMENT_RCOND, check_solver
from .fit._solvers import GaussNewtonArmijo
from .fit._specs import as_idm, make_specs
from .io import Recording

HYSTERESIS = ("d33", "c_p", "alpha", "beta", "gamma")
FRICTION = ("mu_s", "mu_k", "sigma0", "sigma1", "sigma2", "v_s")
#: start points screened per stage, and how many of the best are refined
N_STARTS = 32
REFINE = 3
#: periods of each stepping recording that the friction stage's screen simulates
SCREEN_CYCLES = 5
#: Every parameter identified by default (unless the case gives it as known).
DEFAULT_FREE = HYSTERESIS + FRICTION


def default_solver():
    """The least-squares solver of every stage: optimistix's Levenberg-Marquardt, which
    stops once an accepted step moves every transformed parameter by less than 1e-6
    (far below a standard error) and no residual by more than 1e-6 um."""
    return optx.LevenbergMarquardt(rtol=1e-6, atol=1e-6)


def _stretch(free, params, results) -> np.ndarray:
    """Diagonal preconditioning of the joint fit: the inverse norm of each parameter's
    Jacobian column in the solver's variable (from the stages that fitted it), so that
    Levenberg-Marquardt's isotropic damping acts like Marquardt's scaled one across the
    long, narrow valleys of this problem (d33 against alpha: |correlation| > 0.99)."""
    specs = {s.name: s for s in make_specs(as_idm(params), free)}
    norm = {}
    for res in results:
        for i, n in enumerate(res.names):
            if n in specs and np.all(np.isfinite(res.jacobian[:, i])):
                c = float(
                    np.linalg.norm(res.jacobian[:, i]) * abs(specs[n].dvalue_dy(res.values[n]))
                )
                norm[n] = max(norm.get(n, 0.0), c)
    c = np.array([norm.get(n, np.nan) for n in free])
    ok = np.isfinite(c) & (c > 0)
    if not ok.any():
        return np.ones(len(free))
    c = np.where(ok, c, np.exp(np.mean(np.log(c[ok]))))
    return np.exp(np.mean(np.log(c))) / c


def default_free(recordings, known=(), params: IDMParams | None = None) -> tuple[str, ...]:
    """The parameters :func:`identify` fits by default: :data:`DEFAULT_FREE` minus the
    friction when there is no stepping recording, minus `c_p` when every recording is
    a quasi-static fixed-body one (:func:`idm_jax.rig_form`: the PE's damping does not
    act there), minus the `known` ones."""
    kinds = {r.experiment for r in recordings}
    free = HYSTERESIS + (FRICTION if "stepping" in kinds else ())
    p = IDMParams() if params is None else params
    if isinstance(known, dict) and known:
        p = p.replace(**known)
    if all(rig_form(r, p) == "quasi_static" for r in recordings):
        free = tuple(n for n in free if n != "c_p")
    return tuple(n for n in free if n not in set(known))


def identify(
    recordings: Sequence[Recording],
    params: IDMParams | None = None,
    *,
    free: Sequence[str] | None = None,
    known: dict | None = None,
    n_starts: int = N_STARTS,
    refine: int = REFINE,
    screen_cycles: int = SCREEN_CYCLES,
    drive: str = "auto",
    max_steps: int = 60,
    seed: int = 0,
    solver=None,
    joint_solver=None,
    extra_starts: Sequence[dict] = (),
    progress: bool = False,
    compile_ahead: bool = True,
) -> Identification:
    """Identify the IDM's parameters from recordings, with no start values needed.

    **Arguments:**

    - `recordings`: :class:`~idm_jax.io.Recording` list (fixed-body and/or stepping).
    - `params`: the constants that are not fitted (default :class:`IDMParams`) and the
      values of the parameters that no stage searches.
    - `free`: the names to fit (default :func:`default_free`: every parameter the
      recordings excite, minus `known`).
    - `known`: constants the user knows (case.json's ``parameters``): applied to
      `params` and never fitted.
    - `n_starts`: start points screened per stage; `refine`: how many of the best are
      refined by the batched Levenberg-Marquardt; `screen_cycles`: periods of each
      stepping recording used by the friction stage.
    - `drive`: ``"auto"`` (decided by the data, see the module docstring) or a source
      of :meth:`~idm_jax.io.Recording.waveform`.
    - `max_steps`: step limit of each least-squares run; `seed`: of the starts.
    - `solver`: the solver of the screened starts' refinement (default
      :func:`default_solver`, Levenberg-Marquardt); `joint_solver`: the one of the last,
      joint stage, which starts near the optimum (default
      :class:`~idm_jax.fit.GaussNewtonArmijo`, its SVD blind to directions 1e6 times less
      determined than the best).
    - `extra_starts`: start points of the user's (dicts name -> value) screened beside
      the drawn ones (missing names take the drawn point's values).
    - `progress`: stage and step messages on stderr.
    - `compile_ahead`: compile the later stages' programs in a background thread while
      the first stage runs (:mod:`idm_jax._ahead`; on a CPU the solves of a stage use
      about one core).

    **Returns:** an :class:`Identification`.
    """
    t_start = time.perf_counter()
    solver = default_solver() if solver is None else check_solver(solver)
    joint_solver = (
        GaussNewtonArmijo(rtol=1e-6, atol=1e-6, linear_solver=lx.SVD(rcond=DECREMENT_RCOND))
        if joint_solver is None
        else check_solver(joint_solver)
    )
    # a validation-only record (role: validate) is never fitted: it is left out
    if any(r.experiment == "spring_slider" for r in recordings):
        raise FitError(
            "spring_slider recordings are not IDM runs: fit them with "
            "idm_jax.slider.fit_friction (or `idm diagnose` on their case)"
        )
    recordings = [r for r in recordings if r.fit_weights().any()]
    if not recordings:
        raise FitError("identify needs at least one recording to fit (not role: validate)")
    known = dict(known or {})
    params = IDMParams() if params is None else params
    params = params.replace(**known) if known else params
    free = default_free(recordings, known, params) if free is None else tuple(free)
    clash = sorted(set(free) & set(known))
    if clash:
        raise FitError(f"{', '.join(clash)}: given as known, so not fitted; drop them from free")
    unknown = [n for n in free if n not in PARAMETER_TABLE]
    if unknown:
        raise FitError(f"unknown parameter(s) {unknown}: use the model's symbols")
    rng = np.random.default_rng(seed)
    base = params.to_floats()
    fixed = [r for r in recordings if r.experiment == "fixed_body"]
    stepping = [r for r in recordings if r.experiment == "stepping"]
    has_drive = all(bool(r.drive) for r in recordings)
    # a slow record (the quasi-static rig) shows the half sample by which a hold delays
    # the command: there the V column may be a monitor of the PE's voltage, not the DA
    # converter's staircase, and its linear interpolation is screened too
    slow = all(rig_form(r, params) == "quasi_static" for r in recordings)
    auto = ["held", "drive"] if has_drive else (["held", "linear"] if slow else ["held"])
    candidates = [drive] if drive != "auto" else auto
    stages: list[Stage] = []
    stage_fits: list[FitResult] = []
    n_tried = 0
    current = params
    hyst = [n for n in free if n in HYSTERESIS]
    fric = [n for n in free if n in FRICTION]
    chosen = candidates[0]
    hyst_stage = bool(fixed and hyst)
    stage2_free = fric if hyst_stage else hyst + fric
    step_stage = bool(stepping and stage2_free)
    short = [shorten(r, screen_cycles) for r in stepping]
    vscale = voltage_scale(recordings)
    starts1 = (
        with_extra(draw(hyst, n_starts, rng, base, vscale), extra_starts, hyst)
        if hyst_stage
        else []
    )
    # the shapes of the stepping stage's starts (their values come after the first stage)
    n2 = n_starts * (2 if len(stage2_free) > 6 else 1)
    shape2 = with_extra(
        draw(stage2_free, n2, np.random.default_rng(0), base, vscale), extra_starts, stage2_free
    )
    name2 = "friction" if hyst_stage else "joint-screen"
    first_drive = Pending()  # the source the first stage's screen ranks first
    whole = stepping if any(len(a) < len(b) for a, b in zip(short, stepping)) else None
    first = (
        ("hysteresis", fixed, None, hyst, starts1)
        if hyst_stage
        else (name2, short, None, stage2_free, shape2)
    )
    later = (name2, short, whole, stage2_free, shape2) if hyst_stage and step_stage else None
    jobs = (
        warm_jobs(
            params,
            first,
            later,
            (recordings, free),
            candidates,
            first_drive,
            refine,
            solver,
            joint_solver,
        )
        if compile_ahead and (hyst_stage or step_stage)
        else []
    )
    ahead = Ahead(jobs)
    try:
        if hyst_stage:
            top, st = _stage(
                "hysteresis",
                current,
                fixed,
                hyst,
                starts1,
                sources=candidates,
                refine=refine,
                max_steps=max_steps,
                progress=progress,
                scale_d33="d33" in hyst,
                solver=solver,
                ahead=ahead,
                screened_drive=first_drive,
            )
            stages.append(st)
            stage_fits.append(top)
            n_tried += st.starts
            chosen = st.drive
            current = current.replace(**top.values)
            candidates = [chosen]
        if step_stage:
            starts = with_extra(
                draw(stage2_free, n2, rng, current.to_floats(), vscale),
                extra_starts,
                stage2_free,
            )
            top, st = _stage(
                name2,
                current,
                short,
                stage2_free,
                starts,
                sources=candidates,
                refine=refine,
                max_steps=max_steps,
                progress=progress,
                scale_d33=False,
                solver=solver,
                ahead=ahead,
                screened_drive=first_drive,
                chi2_tol=STAGE_CHI2_TOL if hyst_stage else CHI2_TOL,
                whole=whole if hyst_stage else None,
            )
            stages.append(st)
            stage_fits.append(top)
            n_tried += st.starts
            chosen = st.drive
            current = current.replace(**top.values)
        ahead.wait("joint")
    finally:
        first_drive.set(None)  # a warm-up still waiting for a source gives up
        ahead.close()
    # stage 3: everything, every recording, full length
    t3 = time.perf_counter()

    def joint(solver_, label, stretch=None):
        return _refit(
            current,
            [recordings],
            list(free),
            None,
            chosen,
            label,
            solver_,
            chi2_tol=CHI2_TOL,
            max_steps=max_steps,
            progress=progress,
            stretch=stretch,
        )[0]

    final_solver = joint_solver
    final = joint(joint_solver, "identify joint", _stretch(free, current, stage_fits))
    if final.status in (SOLVER_FAILED, ODE_FAILED, MAX_STEPS):
        # Gauss-Newton left the region, or its steps stalled short of the optimum
        final_solver = solver
        final = joint(solver, "identify joint (Levenberg-Marquardt)")
    stages.append(
        Stage(
            name="joint",
            free=tuple(free),
            recordings=tuple(r.name for r in recordings),
            starts=1,
            refined=1,
            best_rmse=final.rmse_total,
            time_s=time.perf_counter() - t3,
            drive=chosen,
        )
    )
    final = robust(final, recordings)
    final, notes, st = probe(final, current, recordings, chosen, final_solver, progress)
    stages.append(st)
    if not stepping:
        notes.append(
            "the recordings hold no stepping run: the friction parameters "
            "(mu_s, mu_k, sigma0, sigma1, sigma2, v_s) do not act on a fixed body "
            "and were not fitted"
        )
    return finish(final, stages, n_tried + 1, chosen, time.perf_counter() - t_start, notes)


__all__ = [
    "DEFAULT_FREE",
    "FRICTION",
    "HYSTERESIS",
    "Identification",
    "NOISE_TOLERANCE",
    "SEARCH_BOX",
    "Stage",
    "default_free",
    "identify",
]
