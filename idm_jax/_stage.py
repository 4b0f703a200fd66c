"""One stage of :func:`idm_jax.identify`: screen the starts by simulation, refine the
best by batched least squares (the stage's stop tolerances), and continue the best on
the whole recordings."""

from __future__ import annotations

import sys
import time

import numpy as np

from ._ahead import Ahead, Pending
from ._identified import NOISE_TOLERANCE, Stage
from ._multistart import IDENTIFY_CONFIG, screen
from .fit import FitResult, fit_batch

#: A stage has converged when an accepted step gains less than this many residual
#: variances of sum of squares (the parameters then lie within ~0.1 standard errors of
#: the optimum along the step).
CHI2_TOL = 0.01
#: The friction stage (after a hysteresis stage) stops sooner, at a gain of one residual
#: variance (within ~1 standard error along the step): the joint stage starts there and
#: polishes. (The hysteresis stage does not: its Levenberg-Marquardt crawls along the
#: Bouc-Wen valley with small gains per step, and stopped there the joint stage ends
#: above the noise.)
STAGE_CHI2_TOL = 1.0
#: Every stage's small-gain stop is gated on the Gauss-Newton decrement: it stops only
#: once the linearised optimum is within ~3 standard errors (a decrement of 10 residual
#: variances). Small gains alone also come from steps that crawl along a curved valley
#: (mu_k against v_s and sigma2 in the Stribeck curve: measured decrements of 80-2800
#: there); a tighter gate fights the ODE solver's own error (near the optimum, steps
#: that the linearisation says gain a few variances are rejected).
DECREMENT_TOL = 10.0
#: Rounds of refinement per stage: while no refined start explains the data to its
#: noise, the next-best screened starts are refined.
ROUNDS = 3


def _explained(res: FitResult) -> bool:
    """Whether every recording's residual is within NOISE_TOLERANCE of its noise."""
    return all(res.rmse[k] <= NOISE_TOLERANCE * res.noise[k] for k in res.rmse)


def _refit(params, rec_lists, free, starts, drive, label, solver, *, chi2_tol, **kw):
    """One batched least-squares run of an identification stage: the stage's ODE solves
    (:data:`IDENTIFY_CONFIG`), its stop test gated on the decrement (:data:`DECREMENT_TOL`)."""
    return fit_batch(
        params,
        rec_lists,
        free,
        starts=starts,
        drive=drive,
        config=IDENTIFY_CONFIG,
        label=label,
        solver=solver,
        chi2_tol=chi2_tol,
        decrement_tol=DECREMENT_TOL,
        **kw,
    )


def _stage(
    name,
    params,
    recs,
    free,
    starts,
    *,
    sources,
    refine,
    max_steps,
    progress,
    scale_d33,
    solver,
    ahead: Ahead,
    screened_drive: Pending,
    chi2_tol: float = CHI2_TOL,
    whole=None,
):
    """Screen `starts` by simulation on `recs`, refine the best `refine` there by
    batched LM, stopped at `chi2_tol`, and continue the best on `whole` (optional:
    the full recordings that `recs` shortens; one lane).

    With several drive sources, the starts are screened under each, and the sources are
    refined in the order of their best screened residual until one explains the data to
    within its noise (the better fit is kept if none does). Programs that `ahead`
    compiles (jobs ``"<name>:screen:<source>"``, ``"<name>:refine:<source>"``,
    ``"<name>:whole:<source>"``) are
    waited for, not compiled twice; `screened_drive` is set to the source screened best.
    """
    t0 = time.perf_counter()
    screened = {}
    for src in sources:
        ahead.wait(f"{name}:screen:{src}", f"{name}:screen:*")  # "*": a pending source
        screened[src] = screen(params, recs, free, starts, drive=src, scale_d33=scale_d33)
    order = sorted(screened, key=lambda src: screened[src][1][0])
    screened_drive.set(order[0])
    n_data = sum(len(r) for r in recs)
    top, drive, refined = None, order[0], 0
    for src in order:
        for rnd in range(ROUNDS):  # the next-best screened starts while none explains
            picked = screened[src][0][rnd * refine : (rnd + 1) * refine]
            if not picked:
                break
            ahead.wait(f"{name}:refine:{src}", f"{name}:refine:*")
            if progress:
                rms = np.sqrt(screened[src][1][rnd * refine] / n_data) * 1e9
                print(
                    f"identify {name}: {len(starts)} starts screened with the {src!r} "
                    f"drive; refining {len(picked)} (round {rnd + 1}, best screened "
                    f"{rms:.3g} nm)",
                    flush=True,
                    file=sys.stderr,
                )
            res = _refit(
                params,
                [recs] * len(picked),
                free,
                picked,
                src,
                f"identify {name}",
                solver,
                chi2_tol=chi2_tol,
                max_steps=max_steps,
                progress=progress,
                until="best",
            )
            refined += len(picked)
            best = min(res, key=lambda r: r.cost if np.isfinite(r.cost) else np.inf)
            if top is None or best.cost < top.cost:
                top, drive = best, src
            if _explained(best):
                break
        if _explained(top):
            break
    if whole is not None:
        ahead.wait(f"{name}:whole:{drive}", f"{name}:whole:*")
        start = [{n: top.values[n] for n in free}]
        label = f"identify {name} (whole recordings)"
        top = _refit(
            params,
            [whole],
            free,
            start,
            drive,
            label,
            solver,
            chi2_tol=chi2_tol,
            max_steps=max_steps,
            progress=progress,
        )[0]
    st = Stage(
        name=name,
        free=tuple(free),
        recordings=tuple(r.name for r in recs),
        starts=len(starts) * len(sources),
        refined=refined,
        best_rmse=top.rmse_total,
        time_s=time.perf_counter() - t0,
        drive=drive,
    )
    return top, st
