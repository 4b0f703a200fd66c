"""The diagnosis: baseline fit, locate, name (score tests, refits), decide."""

from __future__ import annotations

import dataclasses
import time

from .. import effects as E
from .._multistart import IDENTIFY_CONFIG
from .._params import IDMParams
from .._rig import drive_bandwidth, pe_resonance, rig_form
from .._simulate import SimulationError
from ..fit import FitError
from ..fit._specs import as_idm
from ..identification import default_free, identify
from ..io import Case
from ._drive import infer_drive
from ._locate import Location, locate
from ._name import Score, fitted_mask, loo_ssr, probe_columns, score_tests
from ._progress import _log as _log
from ._refit import (
    RESTART_LINEAR as RESTART_LINEAR,
    RESTART_LOG as RESTART_LOG,
    _eliminate as _eliminate,
    _refit_candidates,
    _restart as _restart,
    _swap,
)
from ._rule import (
    ALT_SHARE as ALT_SHARE,
    DBIC_MIN as DBIC_MIN,
    EXPLAIN_MIN as EXPLAIN_MIN,
    EXPLAIN_TOTAL_MIN as EXPLAIN_TOTAL_MIN,
    LOO_MAX as LOO_MAX,
    PRACTICAL_MIN as PRACTICAL_MIN,
    PRACTICAL_NEXT as PRACTICAL_NEXT,
    RHO_DONE as RHO_DONE,
    RHO_OK as RHO_OK,
    TOP_CLOSE as TOP_CLOSE,
    TOP_CLOSE_MAX as TOP_CLOSE_MAX,
    Z_MIN as Z_MIN,
    Step as Step,
    _judge,
    _noise as _noise,
    _rho as _rho,
    _share,
)
from ._setting import Setting
from ._validate import has_validation, validate_by_recording, validate_rmse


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
    if any(r.experiment == "spring_slider" for r in case.recordings):
        raise FitError(
            "a spring-slider case: diagnose it with idm_jax.slider.diagnose (the command "
            "`idm diagnose` chooses it by itself); this diagnosis is the IDM's"
        )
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
    setting = Setting(
        recs, everything, n, validating, rtol, atol, refit_steps, progress, t0, timings
    )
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
        practical = PRACTICAL_MIN if rnd == 0 else PRACTICAL_NEXT
        sig = [s for s in scores if s.z > Z_MIN]
        # The linearised removal (LM, in noise-variance units) must already matter
        # against the noise energy n sigma^2: a candidate short of the rule's practical
        # threshold by its own score is not refitted (a control's round ends here)
        slight = [s for s in sig if s.lm < practical * n]
        if slight:
            _log(
                progress,
                "significant but too slight to matter (LM < "
                f"{practical:g} n): " + ", ".join(s.effect for s in slight),
                t0,
            )
        sig = [s for s in sig if s.lm >= practical * n]
        todo = sig[:top]
        if len(todo) > 1 and todo[0].lm > 4 * todo[1].lm:
            todo = todo[:1]  # a clear winner: no need to refit the runner-up
        # confounded candidates (close statistics) are all refitted, up to TOP_CLOSE_MAX:
        # the linearisation at a poor fit can rank the right one third
        todo += [s for s in sig[len(todo) : TOP_CLOSE_MAX] if s.lm >= TOP_CLOSE * todo[0].lm]
        loo0 = 0.0 if validating else loo_ssr(current, recs)
        fits, sigma = _refit_candidates(current, cur_free, todo, remaining, setting, sigma, rnd)
        tried = _judge(fits, current, setting, sigma, loo0, v_cur, practical)
        steps.extend(tried)
        good = [st for st in tried if st.accepted]
        if not good:
            break
        best = min(good, key=lambda st: st.delta_bic)
        best.alternatives = [
            (st.effect, st.delta_bic)
            for st in good
            if st is not best
            and st.delta_bic - best.delta_bic < max(DBIC_MIN, ALT_SHARE * abs(best.delta_bic))
        ]
        accepted.append(best)
        current = best.fit
        v_cur = validate_rmse(current.model, everything) if validating else None
        cur_free = list(best.fit.names)
        remaining.remove(best.effect)

    # 4. backward elimination: with two effects in, is each still needed? (a confounded
    # effect accepted first can be redundant once the right one is in)
    if len(accepted) > 1:
        current, accepted = _eliminate(base, current, accepted, setting)
    # ... and is each the better of the effects its round could not tell apart, now
    # that the others are in?
    if len(accepted) > 1:
        current, accepted = _swap(base, current, accepted, steps, setting)

    # 5. decide
    unmodelled = _rho(current, sigma) > RHO_OK
    if unmodelled and accepted:
        share = _share(base.cost, current.cost, n, sigma)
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
