"""The diagnosis: baseline fit, locate, name (score tests, refits), decide."""

from __future__ import annotations

import dataclasses
import math
import sys
import time

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .. import effects as E
from .._model import IDM
from .._multistart import IDENTIFY_CONFIG
from .._params import IDMParams
from .._rig import drive_bandwidth, pe_resonance, rig_form
from .._simulate import SimulationError
from ..fit import FitError, fit
from ..fit._specs import as_idm
from ..identification import default_free, identify
from ..io import Case
from ._drive import infer_drive
from ._locate import Location, locate, noise_floor
from ._name import (
    Score,
    bic,
    fit_fields,
    fitted_mask,
    loo_ssr,
    probe_columns,
    scan_start,
    score_tests,
)
from ._validate import has_validation, validate_by_recording, validate_rmse

# ---- the decision rule (calibrated on the concealed cases, see docs/diagnosis.md)
#: a fit "explains the data" when its rmse is within this factor of the noise floor
RHO_OK = 1.15
#: BIC improvement an effect must bring (strong evidence on Kass & Raftery's scale)
DBIC_MIN = 10.0
#: share of the current excess residual energy (above the noise) an effect must remove
EXPLAIN_MIN = 0.25
#: practical significance: the energy a refit removes, as a share of the noise energy
#: n sigma^2 (0.1: the RMS residual drops by at least ~5 % of the noise floor). With
#: 10^4 samples BIC alone calls a 1 % drop of the squared residual strong evidence; a
#: model at 1.01x the noise has nothing left that matters to remove
PRACTICAL_MIN = 0.1
#: share of the baseline's excess energy the accepted effects must explain together when
#: a significant residual remains; below it they are withdrawn (never name the least bad)
EXPLAIN_TOTAL_MIN = 0.8
#: score test: a candidate is refitted only if its normal score exceeds this (p < 3e-7)
Z_MIN = 5.0
#: a refit whose held-out error (leave one recording out) exceeds the current model's
#: by more than this factor is rejected: it fits the recordings it saw, not the device
LOO_MAX = 1.5
#: a candidate whose LM statistic is within this factor of the best one's is refitted
#: too (up to TOP_CLOSE_MAX candidates a round)
TOP_CLOSE = 0.5
TOP_CLOSE_MAX = 3
#: a refit within this factor of the noise floor that removes 98 % of the excess ends the
#: round's refits (the remaining candidates cannot do measurably better)
RHO_DONE = 1.02


@dataclasses.dataclass
class Step:
    """One accepted or rejected refit."""

    effect: str
    fit: object  # FitResult
    delta_bic: float
    loo_ratio: float  # held-out SSR of the extended model / of the current one
    explained: float  # share of the current excess energy removed
    accepted: bool
    reason: str


@dataclasses.dataclass
class Diagnosis:
    """Everything :func:`diagnose` found; :meth:`report` is the diagnosis report
    (docs/data-formats.md)."""

    case: Case
    baseline: object  # FitResult of the paper's model
    final: object  # FitResult of the selected model
    location: Location
    noise: float
    scores: list[list[Score]]  # score tests, one list per round
    steps: list[Step]
    detected: list[Step]
    unmodelled: bool
    free: tuple[str, ...]
    time_s: float
    timings: dict
    # the learned term's description when unmodelled (idm_jax.neural.close_gap)
    learned: dict | None = None
    # held-out RMS errors [m] over the validate windows and recordings (fit_split,
    # role): {"baseline": ..., "final": ...}; None when the case validates nothing
    validate: dict | None = None
    # how each fixed-body recording's rig is simulated (idm_jax.rig_form)
    rig: dict = dataclasses.field(default_factory=dict)

    def report(self) -> dict:
        """The diagnosis report (docs/data-formats.md), exactly its keys."""
        from ._report import make_report

        return make_report(self)

    def verdict(self) -> str:
        from ._report import verdict

        return verdict(self)


def _log(progress, msg, t0):
    if progress:
        sys.stderr.write(f"[diagnose {time.perf_counter() - t0:6.1f} s] {msg}\n")
        sys.stderr.flush()


def _offset_mode(mode: str, rec) -> str:
    """The sensor-offset mode of `rec` for the diagnosis's `sensor_offset` `mode`."""
    if mode == "auto":
        return "drift" if rec.experiment == "fixed_body" else "constant"
    return mode


def _seen(recs, res):
    """(recordings, residuals, predictions) cut to the samples the fits see (fit_split,
    role): what :func:`locate` is given."""
    out, r, p = [], {}, {}
    for rec in recs:
        m = rec.fit_weights() > 0
        if not m.any():
            continue
        out.append(dataclasses.replace(rec, t=rec.t[m], V=rec.V[m], x=rec.x[m]))
        r[rec.name], p[rec.name] = res.residuals[rec.name][m], res.predictions[rec.name][m]
    return out, r, p


def _noise(res, recs) -> float:
    """The noise floor of a fit's residual on the samples it saw."""
    seen = [(r, r.fit_weights() > 0) for r in recs]
    return noise_floor([res.residuals[r.name][m] for r, m in seen if m.any()])


def _rho(res, sigma):
    return res.rmse_total / sigma if sigma > 0 else float("inf")


#: factors applied to an effect's fitted parameters to restart a refit that stopped in a
#: local minimum (linear parameters; log parameters get RESTART_LOG)
RESTART_LINEAR = (2.0, 0.5)
RESTART_LOG = (3.0, 1.0 / 3.0)


def _restart(name, res, recs, rtol, atol, max_steps, progress, t0, sigma):
    """Refit from the effect's fitted values scaled by :data:`RESTART_LINEAR` (the
    baseline parameters at the refit's values); keep the best. A nonlinear effect
    confounded with friction (``normal_force_modulation``) can stop at about half its
    strength with the friction parameters compensating."""
    cls = E.get_effect(name)
    eff = next(e for e in res.model.effects if e.name == name)
    best = res
    for k in range(len(RESTART_LINEAR)):
        kw = {}
        for f in fit_fields(cls):
            transform = cls.param_info.get(f, ("linear", 1.0))[0]
            fac = (RESTART_LOG if transform == "log" else RESTART_LINEAR)[k]
            kw[f] = jnp.asarray(float(getattr(eff, f)) * fac, dtype=float)
        new = eqx.tree_at(lambda e: tuple(getattr(e, f) for f in kw), eff, tuple(kw.values()))
        effs = tuple(new if e.name == name else e for e in res.model.effects)
        model = IDM(res.model.params, effs)
        _log(
            progress,
            f"restart {name} from " + ", ".join(f"{f}={float(v):.3g}" for f, v in kw.items()),
            t0,
        )
        try:
            r2 = fit(
                model,
                recs,
                list(res.names),
                max_steps=max_steps,
                rtol=rtol,
                atol=atol,
                progress=progress,
                throw=False,
            )
        except FitError:
            continue
        _log(progress, f"  rmse {r2.rmse_total:.3g} m (was {best.rmse_total:.3g} m)", t0)
        if np.isfinite(r2.cost) and r2.cost < best.cost:
            best = r2
        if _rho(best, sigma) <= RHO_OK:
            break
    return best


def _eliminate(base, current, accepted, recs, n, rtol, atol, max_steps, progress, t0):
    """Refit the selected model without each accepted effect in turn (from the selected
    fit's values); drop the one whose removal costs least if that costs less than
    :data:`DBIC_MIN` in BIC. The survivors are ordered by what removing them costs
    (most needed first)."""
    k_full = len(current.names)
    b_full = bic(current.cost, n, k_full)
    cost_of = {}
    reduced = {}
    for st in accepted:
        effs = tuple(e for e in current.model.effects if e.name != st.effect)
        model = IDM(current.model.params, effs)
        free = [f for f in current.names if not f.startswith(st.effect + ".")]
        try:
            res = fit(
                model,
                recs,
                free,
                max_steps=max_steps,
                rtol=rtol,
                atol=atol,
                progress=progress,
                throw=False,
            )
        except FitError:
            continue
        if not np.isfinite(res.cost):
            continue
        cost_of[st.effect] = bic(res.cost, n, len(res.names)) - b_full
        reduced[st.effect] = res
        _log(
            progress,
            f"without {st.effect}: rmse {res.rmse_total:.3g} m, BIC +{cost_of[st.effect]:.1f}",
            t0,
        )
    if cost_of:
        weakest = min(cost_of, key=cost_of.get)
        if cost_of[weakest] < DBIC_MIN:
            _log(progress, f"{weakest} is not needed once the others are in: dropped", t0)
            for st in accepted:
                if st.effect == weakest:
                    st.accepted = False
                    st.reason = "dropped: redundant once the other effect(s) are in"
            accepted = [st for st in accepted if st.effect != weakest]
            current = reduced[weakest]
            if len(accepted) == 1:  # its fit is now the selected one, against the baseline
                st = accepted[0]
                st.fit = current
                st.delta_bic = bic(current.cost, n, len(current.names)) - bic(
                    base.cost, n, len(base.names)
                )
            cost_of.pop(weakest)
    accepted.sort(key=lambda st: -cost_of.get(st.effect, math.inf))
    return current, accepted


def diagnose(
    case: Case,
    *,
    candidates=None,
    max_effects: int = 2,
    top: int = 2,
    free=None,
    max_steps: int = 60,
    refit_steps: int = 40,
    rtol: float = 1e-7,
    atol: float = 3e-5,
    progress: bool = False,
    learn: bool = False,
    learn_options: dict | None = None,
    sensor_offset: str | None = "drift",
) -> Diagnosis:
    """Diagnose a case: fit the paper's model, locate the residual, name the missing
    effect(s) of the library, refit, decide.

    **Arguments:**

    - `case`: an :class:`idm_jax.io.Case` (``io.read_case(folder)``).
    - `candidates`: effect names to consider (default: the whole vocabulary).
    - `max_effects`: how many effects to add at most (greedy, one per round).
    - `top`: candidates refitted per round (the best by score test).
    - `free`: baseline parameters to fit (default
      :func:`idm_jax.identification.default_free`: every parameter the recordings
      excite, minus those the case's ``parameters`` fix). The baseline is
      :func:`idm_jax.identify` (multi-start, staged; no start values), and every later
      fit replays the command the way it found it (``drive``: held or analytic).
    - `max_steps` (the baseline's), `refit_steps`, `rtol`, `atol`: Levenberg-Marquardt
      limits (a fit
      stops once an accepted step moves no sample by more than ``atol`` um, 0.03 nm:
      far below any sensor's noise; see :func:`idm_jax.fit`).
    - `progress`: print what it is doing (and the fits' progress) on stderr.
    - `sensor_offset`: the sensor's zero in every fit
      (:attr:`idm_jax.io.Recording.sensor_offset`), solved for and never blamed on an
      effect. Default ``"drift"``: an unknown offset and linear drift in every
      recording. ``"auto"``: the drift in fixed-body recordings, an offset only in
      stepping runs (there a drift of the zero is a change of the mean step rate, and
      a drift term takes up part of the slope by which a force along the track
      shows). None keeps each recording's own.
    - `learn`: when the verdict is ``unmodelled``, fit a learned term
      (:func:`idm_jax.neural.close_gap`, options `learn_options`) and describe it in
      the report's ``learned`` section.

    **Returns:** a :class:`Diagnosis`; ``.report()`` is the diagnosis report
    (docs/data-formats.md) and ``.verdict()`` a short text for a person.
    """
    t0 = time.perf_counter()
    timings = {}
    recs = []
    for r in case.recordings:
        d = None if r.drive else infer_drive(r)
        if d is not None:  # the analytic drive reproduces the V column (see _drive)
            _log(
                progress,
                f"{r.name}: no drive object; the V column is a {d['shape']} "
                f"{d['direction']} drive, {d['V_max']:.4g} V, T = {d['T']:.6g} s",
                t0,
            )
            r = dataclasses.replace(r, drive=d)
        if sensor_offset is not None:
            r = dataclasses.replace(r, sensor_offset=_offset_mode(sensor_offset, r))
        recs.append(r)
    case = dataclasses.replace(case, recordings=recs)
    candidates = tuple(E.VOCABULARY if candidates is None else candidates)
    params = IDMParams(**case.parameters)
    rig = {r.name: rig_form(r, params) for r in recs if r.experiment == "fixed_body"}
    for r in recs:
        if rig.get(r.name) == "quasi_static":
            _log(
                progress,
                f"{r.name}: drive bandwidth {drive_bandwidth(r.t, r.V):.3g} Hz, the PE's mode "
                f"at {pe_resonance(params):.3g} Hz: the quasi-static rig (x_p = d33 V - h)",
                t0,
            )
    validating = has_validation(recs)
    # a validation-only record (role: validate) is predicted, never part of a fit
    held_out = [r for r in recs if not r.fit_weights().any()]
    recs = [r for r in recs if r.fit_weights().any()]
    case = dataclasses.replace(case, recordings=recs)
    stepping = any(r.experiment == "stepping" for r in recs)
    if not stepping:  # the rig has no friction
        candidates = tuple(c for c in candidates if E.get_effect(c).acts_on_fixed_body)
    n = int(fitted_mask(recs).sum())  # the samples the fits see (fit_split, role)

    # 1. the paper's model, every parameter the recordings excite (no start values)
    free = default_free(recs, case.parameters, params) if free is None else tuple(free)
    if not free:
        raise FitError("every baseline parameter is fixed by the case: nothing to fit")
    _log(
        progress,
        f"{len(recs)} recording(s), {n} samples; identifying the paper's model ({', '.join(free)})",
        t0,
    )
    ident = identify(
        recs,
        params,
        free=free,
        known=case.parameters,
        max_steps=max_steps,
        progress=progress,
    )
    # every later simulation replays the command the way the identification found it
    recs = [dataclasses.replace(r, drive_source=ident.drive) for r in recs]
    held_out = [dataclasses.replace(r, drive_source=ident.drive) for r in held_out]
    everything = recs + held_out
    case = dataclasses.replace(case, recordings=recs)
    base = dataclasses.replace(ident.fit, model=as_idm(ident.fit.model))
    _log(progress, f"the command is modelled as {ident.drive!r}", t0)
    timings["baseline_fit"] = time.perf_counter() - t0
    sigma = _noise(base, recs)
    _log(
        progress,
        f"baseline rmse {base.rmse_total:.3g} m, noise floor {sigma:.3g} m "
        f"({base.rmse_total / sigma:.2f}x)",
        t0,
    )

    v_cur = validate_rmse(base.model, everything) if validating else None
    if validating and v_cur is None:  # the baseline cannot be replayed there
        _log(progress, "the baseline cannot be simulated on the validate samples", t0)
        validating = False
    v_base = v_cur
    if validating:
        _log(progress, f"baseline held-out rmse {v_base:.3g} m (the validate samples)", t0)

    # 2. locate
    loc = locate(*_seen(recs, base), noise=sigma)
    _log(progress, loc.headline(), t0)

    # 3. name, greedily
    current, cur_free = base, list(base.names)
    scores_all, steps, accepted = [], [], []
    remaining = list(candidates)
    for rnd in range(max_effects):
        # The score tests run even when the fit looks like noise: a weak effect can be
        # significant in many samples; the refits and their criteria decide.
        if not remaining or (rnd > 0 and _rho(current, sigma) <= RHO_OK):
            break
        ts = time.perf_counter()
        try:
            # the solver the baseline was identified with (it found the model there)
            cols = probe_columns(
                current.model,
                remaining,
                recs,
                progress=(lambda m: _log(progress, m, t0)) if progress else None,
                config=IDENTIFY_CONFIG,
            )
        except SimulationError as exc:
            _log(progress, f"no score tests: {exc}; nothing more is named", t0)
            break
        scores = score_tests(current, recs, cols, sigma)
        scores_all.append(scores)
        timings[f"score_tests_{rnd + 1}"] = time.perf_counter() - ts
        _log(
            progress,
            "score tests: "
            + ", ".join(
                f"{s.effect} LM={s.lm:.3g} ({100 * s.explained:.0f} %)" for s in scores[:4]
            ),
            t0,
        )
        sig = [s for s in scores if s.z > Z_MIN]
        todo = sig[:top]
        if len(todo) > 1 and todo[0].lm > 4 * todo[1].lm:
            todo = todo[:1]  # a clear winner: no need to refit the runner-up
        # confounded candidates (close statistics) are all refitted, up to TOP_CLOSE_MAX:
        # the linearisation at a poor fit can rank the right one third
        todo += [s for s in sig[len(todo) : TOP_CLOSE_MAX] if s.lm >= TOP_CLOSE * todo[0].lm]
        fits = []
        ssr0 = current.cost
        loo0 = 0.0 if validating else loo_ssr(current, recs)
        for s in todo:
            if (
                fits
                and _rho(fits[-1][1], sigma) <= RHO_DONE
                and (ssr0 - fits[-1][1].cost) >= 0.98 * (ssr0 - n * sigma**2)
            ):
                _log(
                    progress,
                    f"{fits[-1][0]} explains the case to the noise: the other "
                    f"candidates are not refitted",
                    t0,
                )
                break
            tr = time.perf_counter()
            eff = scan_start(current.model, remaining, s.effect, s.step, recs)
            model = IDM(current.model.params, tuple(current.model.effects) + (eff,))
            efree = [f"{s.effect}.{f}" for f in fit_fields(type(eff))]
            _log(
                progress,
                f"refit with {s.effect} (start "
                + ", ".join(f"{f}={float(getattr(eff, f)):.3g}" for f in fit_fields(type(eff)))
                + ")",
                t0,
            )
            try:
                res = fit(
                    model,
                    recs,
                    cur_free + efree,
                    max_steps=refit_steps,
                    rtol=rtol,
                    atol=atol,
                    progress=progress,
                    throw=False,
                )
            except FitError as exc:
                _log(progress, f"refit with {s.effect} failed: {exc}", t0)
                continue
            timings[f"refit_{rnd + 1}_{s.effect}"] = time.perf_counter() - tr
            if np.isfinite(res.cost):
                fits.append((s.effect, res))
                # a better fit gives a less biased noise estimate
                sigma = min(sigma, _noise(res, recs))
        if fits:  # the best refit stopped short of the noise: a local minimum? restart it
            i_best = min(range(len(fits)), key=lambda i: fits[i][1].cost)
            name, res = fits[i_best]
            if _rho(res, sigma) > RHO_OK:
                res = _restart(name, res, recs, rtol, atol, refit_steps, progress, t0, sigma)
                fits[i_best] = (name, res)
                sigma = min(sigma, _noise(res, recs))
        excess0 = max(ssr0 - n * sigma**2, 1e-300)
        tried = []
        for name, res in fits:
            k0, k1 = len(current.names), len(res.names)
            dbic = bic(res.cost, n, k1) - bic(ssr0, n, k0)
            explained = (ssr0 - res.cost) / excess0
            # practical significance: the removed energy matters against the noise's
            practical = (ssr0 - res.cost) / max(n * sigma**2, 1e-300)
            # the held-out veto, always: a fit that explains the recordings it saw but
            # not the device is not an effect of the device. With validate samples
            # (fit_split, role) the prediction error there must drop; else the
            # leave-one-recording-out error must not grow by LOO_MAX
            v_new = validate_rmse(res.model, everything) if validating else None
            if validating:
                loo_ratio = (v_new / max(v_cur, 1e-300)) ** 2 if v_new is not None else math.inf
                loo_ok = loo_ratio < 1.0
                shown = "unsimulable" if v_new is None else f"{v_new:.3g} m"
                _log(progress, f"  {name}: held-out rmse {v_cur:.3g} m -> {shown}", t0)
            else:
                loo_ratio = loo_ssr(res, recs) / max(loo0, 1e-300)
                loo_ok = loo_ratio < LOO_MAX
            ok = (
                dbic < -DBIC_MIN
                and explained >= EXPLAIN_MIN
                and practical >= PRACTICAL_MIN
                and loo_ok
            )
            reason = (
                "accepted"
                if ok
                else "BIC does not improve enough"
                if dbic >= -DBIC_MIN
                else "explains too little of the residual"
                if explained < EXPLAIN_MIN
                else "removes too little energy against the noise's to matter"
                if practical < PRACTICAL_MIN
                else "does not improve the held-out error"
            )
            _log(
                progress,
                f"  {name}: rmse {res.rmse_total:.3g} m, dBIC {dbic:.1f}, "
                f"explains {100 * explained:.0f} % of the excess, held-out ratio "
                f"{loo_ratio:.2f} -> {reason}",
                t0,
            )
            tried.append(Step(name, res, dbic, loo_ratio, explained, ok, reason))
        steps.extend(tried)
        good = [st for st in tried if st.accepted]
        if not good:
            break
        best = min(good, key=lambda st: st.delta_bic)
        accepted.append(best)
        current = best.fit
        v_cur = validate_rmse(current.model, everything) if validating else None
        cur_free = list(best.fit.names)
        remaining.remove(best.effect)

    # 4. backward elimination: with two effects in, is each still needed? (a confounded
    # effect accepted first can be redundant once the right one is in)
    if len(accepted) > 1:
        current, accepted = _eliminate(
            base, current, accepted, recs, n, rtol, atol, refit_steps, progress, t0
        )

    # 5. decide
    unmodelled = _rho(current, sigma) > RHO_OK
    if unmodelled and accepted:
        excess_b = max(base.cost - n * sigma**2, 1e-300)
        share = (base.cost - current.cost) / excess_b
        if share < EXPLAIN_TOTAL_MIN:
            _log(
                progress,
                f"the accepted effects explain only {100 * share:.0f} % of the "
                f"baseline's excess residual: withdrawn",
                t0,
            )
            for st in accepted:
                st.accepted = False
                st.reason = "withdrawn: explains only part of a residual the library cannot"
            accepted, current = [], base
    learned = None
    if unmodelled and learn:  # physics outside the library: learn the missing term
        from ..neural import close_gap_any

        tl = time.perf_counter()
        _log(progress, "unmodelled: fitting a learned term (idm_jax.neural)", t0)
        learned = close_gap_any(
            case, current.model, noise=sigma, progress=progress, **(learn_options or {})
        )
        timings["learned"] = time.perf_counter() - tl
    validate = None
    if validating:
        validate = {
            "baseline": v_base,
            "final": validate_rmse(current.model, everything),
            "baseline_by_recording": validate_by_recording(base.model, everything),
            "final_by_recording": validate_by_recording(current.model, everything),
        }
    timings["total"] = time.perf_counter() - t0
    _log(progress, f"done in {timings['total']:.0f} s", t0)
    return Diagnosis(
        case=case,
        baseline=base,
        final=current,
        location=loc,
        noise=sigma,
        scores=scores_all,
        steps=steps,
        detected=accepted,
        unmodelled=bool(unmodelled),
        free=free,
        time_s=timings["total"],
        timings=timings,
        learned=learned,
        validate=validate,
        rig=rig,
    )
