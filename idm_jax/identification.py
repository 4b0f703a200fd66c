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
   `screen_cycles` periods, the best `refine` refined there. Without fixed-body
   recordings the hysteresis joins this stage.
3. **Joint**: every free parameter, every recording, full length, from the best.

How the command reaches the PE is decided by the data too (``drive="auto"``): when the
recordings carry an analytic `drive` object, stage 1 (or the first screen) is run with
the analytic drive and with the `V` column as a DA converter holds it
(:func:`idm_jax.waveforms.held`), and the better one is kept.

The result is honest about convergence: `success` needs the final solver to have
converged *and* every recording's RMS residual within :data:`NOISE_TOLERANCE` times its
noise estimate; otherwise the warnings say which recording the model does not explain.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from typing import Sequence

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from ._params import PARAMETER_TABLE, IDMParams
from ._simulate import SolverConfig
from .fit import ODE_FAILED, SOLVER_FAILED, FitError, FitResult, fit_batch
from .fit._problem import build_problem
from .fit._solve import check_solver
from .fit._solvers import GaussNewtonArmijo
from .fit._specs import as_idm, make_specs
from .fit._stats import determined, robust_stderr
from .io import Recording

HYSTERESIS = ("d33", "c_p", "alpha", "beta", "gamma")
FRICTION = ("mu_s", "mu_k", "sigma0", "sigma1", "sigma2", "v_s")
#: Every parameter identified by default (unless the case gives it as known).
DEFAULT_FREE = HYSTERESIS + FRICTION
#: The box the starts cover: name -> (kind, low, high). "signed_log": magnitude
#: log-uniform in [low, high], either sign; "log": log-uniform; "linear": uniform;
#: "ratio": mu_k as a fraction of mu_s.
SEARCH_BOX = {
    "alpha": ("linear", 0.0, 3.0),
    "beta": ("signed_log", 1e-5, 1e-2),
    "gamma": ("signed_log", 1e-5, 1e-2),
    "mu_s": ("linear", 0.1, 1.0),
    "mu_k": ("ratio", 0.4, 1.0),
    "sigma0": ("log", 1e5, 1e7),
    "sigma1": ("log", 30.0, 3000.0),
    "sigma2": ("log", 0.1, 10.0),
    "v_s": ("log", 1e-4, 1e-2),
}
#: A recording counts as explained when its RMS residual is within this factor of its
#: noise estimate.
NOISE_TOLERANCE = 1.5
#: A stage has converged when an accepted step gains less than this many residual
#: variances of sum of squares (the parameters then lie within ~0.1 standard errors of
#: the optimum along the step).
CHI2_TOL = 0.01
#: Rounds of refinement per stage: while no refined start explains the data to its
#: noise, the next-best screened starts are refined.
ROUNDS = 3


#: The ODE solves of an identification: Tsit5 at rtol = atol = 1e-7 on the scaled state
#: (within 0.1 nm of an independent scipy integration over 15 held-drive cycles at
#: 100 kHz, tests/test_identify_independent.py; 1.4x fewer steps than 1e-8).
IDENTIFY_CONFIG = SolverConfig(rtol=1e-7, atol=1e-7, adjoint=diffrax.ForwardMode())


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


@dataclasses.dataclass
class Stage:
    """One stage of :func:`identify`: what it fitted and what it cost."""

    name: str
    free: tuple[str, ...]
    recordings: tuple[str, ...]
    starts: int
    refined: int
    best_rmse: float
    time_s: float
    drive: str


@dataclasses.dataclass
class Identification:
    """The outcome of :func:`identify`.

    `fit` is the final joint :class:`~idm_jax.fit.FitResult` (values, standard errors,
    correlations, residuals, predictions); `noise` the noise estimate of each recording
    [m]; `success` whether the fit converged with every recording within
    :data:`NOISE_TOLERANCE` of its noise; `determined` the parameters the data pin;
    `starts` how many start points were tried; `drive` how the command was modelled.
    """

    fit: FitResult
    params: IDMParams
    stages: list[Stage]
    noise: dict[str, float]
    success: bool
    determined: list[str]
    starts: int
    drive: str
    warnings: list[str]
    time_s: float

    @property
    def values(self) -> dict[str, float]:
        return self.fit.values

    @property
    def stderr(self) -> dict[str, float]:
        return self.fit.stderr

    def summary(self) -> str:
        lines = [
            f"identified {len(self.fit.names)} parameters from {self.starts} starts "
            f"in {self.time_s:.1f} s ({'success' if self.success else 'FAILED'}; "
            f"drive: {self.drive})"
        ]
        for st in self.stages:
            lines.append(
                f"  stage {st.name}: {len(st.free)} free, {st.starts} starts, "
                f"{st.refined} refined, rmse {st.best_rmse * 1e9:.2f} nm, "
                f"{st.time_s:.1f} s"
            )
        for n in self.fit.names:
            mark = "" if n in self.determined else "  (not determined)"
            lines.append(f"  {n:>8s} = {self.fit.values[n]: .6g} +- {self.fit.stderr[n]:.3g}{mark}")
        for k, v in self.fit.rmse.items():
            lines.append(f"  rmse {k}: {v * 1e9:.2f} nm = {v / self.noise[k]:.2f} x noise")
        lines += [f"  warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def default_free(recordings, known=()) -> tuple[str, ...]:
    """The parameters :func:`identify` fits by default: :data:`DEFAULT_FREE` minus the
    friction when there is no stepping recording, minus the `known` ones."""
    kinds = {r.experiment for r in recordings}
    free = HYSTERESIS + (FRICTION if "stepping" in kinds else ())
    return tuple(n for n in free if n not in set(known))


def _draw(names, n, rng, base: dict) -> list[dict]:
    """`n` Latin-hypercube points of `names` over :data:`SEARCH_BOX` (others: `base`)."""
    boxed = [nm for nm in names if nm in SEARCH_BOX]
    u = np.empty((n, len(boxed)))
    for j in range(len(boxed)):
        u[:, j] = (rng.permutation(n) + rng.uniform(size=n)) / n
    out = []
    for i in range(n):
        d = dict(base)
        for j, nm in enumerate(boxed):
            kind, lo, hi = SEARCH_BOX[nm]
            if kind == "linear":
                d[nm] = lo + (hi - lo) * u[i, j]
            elif kind == "log":
                d[nm] = math.exp(math.log(lo) + (math.log(hi) - math.log(lo)) * u[i, j])
            elif kind == "signed_log":
                v = 2.0 * u[i, j] - 1.0  # sign and magnitude from one coordinate
                mag = math.exp(math.log(lo) + (math.log(hi) - math.log(lo)) * abs(v))
                d[nm] = math.copysign(mag, v)
            elif kind == "ratio":
                d[nm] = lo + (hi - lo) * u[i, j]  # resolved below (needs mu_s)
        if "mu_k" in boxed:
            d["mu_k"] = d["mu_k"] * d.get("mu_s", base.get("mu_s", 0.55))
        out.append(d)
    return out


@eqx.filter_jit
def _screen_costs(Y, problem):
    """Per start: the residual sum of squares, the one with the best scaling of the
    prediction (exact for d33 on the fixed body: the rig is linear in it), the scale."""

    def one(y):
        ssr = a = b = c = jnp.zeros(())
        bad = jnp.zeros((), bool)
        for p, x, w in zip(problem.predict(y), problem.data, problem.sample_weights):
            ok = jnp.isfinite(p)
            bad = bad | ~jnp.all(ok)
            p = jnp.where(ok, p, 0.0)
            ssr += jnp.sum(w * (p - x) ** 2)
            a += jnp.sum(w * p * x)
            b += jnp.sum(w * p * p)
            c += jnp.sum(w * x * x)
        b = jnp.maximum(b, 1e-300)
        scaled = jnp.where(a > 0, c - a * a / b, c)  # d33 > 0: at best 0 if a <= 0
        return (jnp.where(bad, jnp.inf, ssr), jnp.where(bad, jnp.inf, scaled), a / b)

    return jax.lax.map(one, Y)


def _ys(problem_specs, starts: list[dict]):
    return jnp.asarray([[s.to_y(float(d[s.name])) for s in problem_specs] for d in starts])


def _with_extra(starts: list[dict], extra, names) -> list[dict]:
    """`starts` plus the user's points (their values of `names` over the first start)."""
    out = list(starts)
    for e in extra:
        if any(n in e for n in names):
            out.append({**starts[0], **{n: float(e[n]) for n in names if n in e}})
    return out


def _screen(params, recs, free, starts, *, drive, scale_d33):
    """Simulate every start once: (starts sorted best first, their costs [m^2])."""
    problem, _, recs, specs = build_problem(params, recs, free, IDENTIFY_CONFIG, drive=drive)
    ssr, ssr_scaled, scale = (np.asarray(a) for a in _screen_costs(_ys(specs, starts), problem))
    key = ssr_scaled if scale_d33 else ssr
    key = np.where(np.isfinite(key), key, np.inf)
    order = np.argsort(key)
    out = []
    for i in order:
        d = dict(starts[i])
        if scale_d33 and np.isfinite(scale[i]) and scale[i] > 0:
            d["d33"] = d["d33"] * float(scale[i])
        out.append({k: v for k, v in d.items() if k in free})
    return out, key[order]


def _explained(res: FitResult) -> bool:
    """Whether every recording's residual is within NOISE_TOLERANCE of its noise."""
    return all(res.rmse[k] <= NOISE_TOLERANCE * res.noise[k] for k in res.rmse)


def _stage(
    name, params, recs, free, starts, *, sources, refine, max_steps, progress, scale_d33, solver
):
    """Screen `starts` by simulation, refine the best `refine` by batched LM.

    With several drive sources, the starts are screened under each, and the sources are
    refined in the order of their best screened residual until one explains the data to
    within its noise (the better fit is kept if none does)."""
    t0 = time.perf_counter()
    screened = {
        src: _screen(params, recs, free, starts, drive=src, scale_d33=scale_d33) for src in sources
    }
    order = sorted(screened, key=lambda src: screened[src][1][0])
    n_data = sum(len(r) for r in recs)
    top, drive, refined = None, order[0], 0
    for src in order:
        for rnd in range(ROUNDS):  # the next-best screened starts while none explains
            picked = screened[src][0][rnd * refine : (rnd + 1) * refine]
            if not picked:
                break
            if progress:
                rms = np.sqrt(screened[src][1][rnd * refine] / n_data) * 1e9
                print(
                    f"identify {name}: {len(starts)} starts screened with the {src!r} "
                    f"drive; refining {len(picked)} (round {rnd + 1}, best screened "
                    f"{rms:.3g} nm)",
                    flush=True,
                    file=sys.stderr,
                )
            res = fit_batch(
                params,
                [recs] * len(picked),
                free,
                starts=picked,
                drive=src,
                config=IDENTIFY_CONFIG,
                max_steps=max_steps,
                progress=progress,
                label=f"identify {name}",
                solver=solver,
                until="best",
                chi2_tol=CHI2_TOL,
            )
            refined += len(picked)
            best = min(res, key=lambda r: r.cost if np.isfinite(r.cost) else np.inf)
            if top is None or best.cost < top.cost:
                top, drive = best, src
            if _explained(best):
                break
        if _explained(top):
            break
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


def _shorten(rec: Recording, cycles: int) -> Recording:
    """The first `cycles` periods of a recording (for the screens)."""
    n = int(np.searchsorted(rec.t - rec.t[0], cycles * rec.period() * (1 + 1e-9), side="right"))
    if n >= len(rec) - 1:
        return rec
    drv = dict(rec.drive, cycles=cycles) if rec.drive else None
    return dataclasses.replace(rec, t=rec.t[:n], V=rec.V[:n], x=rec.x[:n], drive=drv)


def identify(
    recordings: Sequence[Recording],
    params: IDMParams | None = None,
    *,
    free: Sequence[str] | None = None,
    known: dict | None = None,
    n_starts: int = 32,
    refine: int = 3,
    screen_cycles: int = 5,
    drive: str = "auto",
    max_steps: int = 60,
    seed: int = 0,
    solver=None,
    joint_solver=None,
    extra_starts: Sequence[dict] = (),
    progress: bool = False,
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
      :class:`~idm_jax.fit.GaussNewtonArmijo`).
    - `extra_starts`: start points of the user's (dicts name -> value) screened beside
      the drawn ones (missing names take the drawn point's values).
    - `progress`: stage and step messages on stderr.

    **Returns:** an :class:`Identification`.
    """
    t_start = time.perf_counter()
    solver = default_solver() if solver is None else check_solver(solver)
    joint_solver = (
        GaussNewtonArmijo(rtol=1e-6, atol=1e-6)
        if joint_solver is None
        else check_solver(joint_solver)
    )
    recordings = list(recordings)
    if not recordings:
        raise FitError("identify needs at least one recording")
    known = dict(known or {})
    params = IDMParams() if params is None else params
    params = params.replace(**known) if known else params
    free = default_free(recordings, known) if free is None else tuple(free)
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
    candidates = [drive] if drive != "auto" else (["held", "drive"] if has_drive else ["held"])
    stages: list[Stage] = []
    stage_fits: list[FitResult] = []
    n_tried = 0
    current = params
    hyst = [n for n in free if n in HYSTERESIS]
    fric = [n for n in free if n in FRICTION]
    chosen = candidates[0]
    if fixed and hyst:
        starts = _with_extra(_draw(hyst, n_starts, rng, base), extra_starts, hyst)
        top, st = _stage(
            "hysteresis",
            current,
            fixed,
            hyst,
            starts,
            sources=candidates,
            refine=refine,
            max_steps=max_steps,
            progress=progress,
            scale_d33="d33" in hyst,
            solver=solver,
        )
        stages.append(st)
        stage_fits.append(top)
        n_tried += st.starts
        chosen = st.drive
        current = current.replace(**top.values)
        candidates = [chosen]
        stage2_free = fric
    else:
        stage2_free = hyst + fric
    if stepping and stage2_free:
        short = [_shorten(r, screen_cycles) for r in stepping]
        starts = _with_extra(
            _draw(
                stage2_free, n_starts * (2 if len(stage2_free) > 6 else 1), rng, current.to_floats()
            ),
            extra_starts,
            stage2_free,
        )
        top, st = _stage(
            "friction" if fixed and hyst else "joint-screen",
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
        )
        stages.append(st)
        stage_fits.append(top)
        n_tried += st.starts
        chosen = st.drive
        current = current.replace(**top.values)
    # stage 3: everything, every recording, full length
    t3 = time.perf_counter()

    def joint(solver_, label, stretch=None):
        return fit_batch(
            current,
            [recordings],
            list(free),
            drive=chosen,
            max_steps=max_steps,
            config=IDENTIFY_CONFIG,
            progress=progress,
            label=label,
            solver=solver_,
            chi2_tol=CHI2_TOL,
            stretch=stretch,
        )[0]

    final = joint(joint_solver, "identify joint", _stretch(free, current, stage_fits))
    if final.status in (SOLVER_FAILED, ODE_FAILED):  # Gauss-Newton left the region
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
    notes = []
    if not stepping:
        notes.append(
            "the recordings hold no stepping run: the friction parameters "
            "(mu_s, mu_k, sigma0, sigma1, sigma2, v_s) do not act on a fixed body "
            "and were not fitted"
        )
    return _finish(
        final, stages, n_tried + 1, chosen, time.perf_counter() - t_start, notes, recordings
    )


def _period_blocks(recordings) -> list[np.ndarray]:
    """Sample indices of every drive period of every recording (in the stacked order)."""
    blocks, i = [], 0
    for rec in recordings:
        n = len(rec)
        per = max(int(round(rec.period() / rec.dt)), 8)
        edges = list(range(0, n, per))
        blocks += [np.arange(i + a, i + min(a + per, n)) for a in edges if n - a >= per // 2]
        i += n
    return blocks


def _robust(final: FitResult, recordings) -> FitResult:
    """`final` with standard errors that hold for coloured noise: the larger of the
    white-noise ones and the period-block sandwich (:func:`idm_jax.fit._stats.robust_stderr`)."""
    blocks = _period_blocks(recordings)
    if len(blocks) <= 2 * len(final.names) or not np.all(np.isfinite(final.jacobian)):
        return final
    r = np.concatenate([final.residuals[rec.name] for rec in recordings])
    rob = robust_stderr(final.jacobian, r, blocks)
    stderr = {n: float(max(final.stderr[n], rob[i])) for i, n in enumerate(final.names)}
    specs = make_specs(as_idm(final.model), final.names)
    return dataclasses.replace(
        final, stderr=stderr, determined=determined(final.values, stderr, specs)
    )


def _finish(
    final: FitResult, stages, n_tried, drive, t_el, notes=(), recordings=()
) -> Identification:
    final = _robust(final, recordings) if recordings else final
    warnings = list(notes) + list(final.warnings)
    noise = {k: float(v) for k, v in final.noise.items()}
    bad = {
        k: final.rmse[k] / noise[k]
        for k in final.rmse
        if not (noise[k] > 0 and final.rmse[k] <= NOISE_TOLERANCE * noise[k])
    }
    for k, ratio in bad.items():
        warnings.append(
            f"{k}: the fitted model leaves {ratio:.1f}x the noise "
            f"({final.rmse[k] * 1e9:.2f} nm against {noise[k] * 1e9:.2f} nm): "
            f"the model misses something there (run `idm diagnose`)"
        )
    success = bool(final.success and not bad)
    params = final.model if isinstance(final.model, IDMParams) else final.model.params
    return Identification(
        fit=final,
        params=params,
        stages=stages,
        noise=noise,
        success=success,
        determined=list(final.determined),
        starts=int(n_tried),
        drive=drive,
        warnings=warnings,
        time_s=t_el,
    )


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
