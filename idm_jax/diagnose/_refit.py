"""The candidate refits: each candidate from its scanned start, a restart out of a local
minimum (the effect's values scaled, then the friction parameters searched again with
the effect in), the backward elimination of an effect redundant once the others are
in, and the swap of an effect for one its round could not tell from it."""

from __future__ import annotations

import dataclasses
import math
import time

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .. import effects as E
from .._ahead import Ahead, Pending
from .._model import IDM
from .._multistart import draw, shorten, voltage_scale
from .._stage import STAGE_CHI2_TOL, _stage
from ..identification import FRICTION, N_STARTS, REFINE, SCREEN_CYCLES, default_solver
from ._name import bic, fit_fields, scan_start
from ._progress import time_left
from ._rule import DBIC_MIN, EXPLAIN_MIN, RHO_DONE, RHO_OK, TIED, _noise, _rho, _share
from ._setting import Setting


def _refit_candidates(current, cur_free, todo, remaining, setting: Setting, sigma, rnd):
    """Refit the `current` model extended by each score-test candidate of `todo` (from
    its scanned start); restart the best refit, and those whose score tests were tied
    with its own, if they stopped short of the noise. Returns
    the finite refits, (effect, FitResult) pairs, and the noise floor `sigma` lowered by
    the better fits' residuals."""
    fits = []
    recs, n, log = setting.recs, setting.n, setting.log
    ssr0 = current.cost
    lm = {}
    for k, s in enumerate(todo):
        if (
            fits
            and _rho(fits[-1][1], sigma) <= RHO_DONE
            and (ssr0 - fits[-1][1].cost) >= 0.98 * (ssr0 - n * sigma**2)
            and s.lm < TIED * lm[fits[-1][0]]
        ):
            log(f"{fits[-1][0]} explains the case to the noise: no other candidate is refitted")
            break
        lm[s.effect] = s.lm
        base_s = setting.timings.get("baseline_fit", 0.0)
        log(
            f"refit {k + 1} of {len(todo)}: "
            + time_left(len(todo) - k, setting.refit_times, base_s)
        )
        tr = time.perf_counter()
        eff = scan_start(current.model, remaining, s.effect, s.step, recs, s.shape)
        model = IDM(current.model.params, tuple(current.model.effects) + (eff,))
        efree = [f"{s.effect}.{f}" for f in fit_fields(type(eff))]
        log(
            f"refit with {s.effect} (start "
            + ", ".join(f"{f}={float(getattr(eff, f)):.3g}" for f in fit_fields(type(eff)))
            + ")"
        )
        res = setting.refit(model, cur_free + efree)
        setting.timings[f"refit_{rnd + 1}_{s.effect}"] = time.perf_counter() - tr
        if res is not None:
            fits.append((s.effect, res))
            sigma = _lowered(sigma, res, ssr0, recs)
    if not fits:
        return fits, sigma
    # The best refit stopped short of the noise: a local minimum? restart it, and every
    # refit whose score test was tied with its own (confounded candidates are compared
    # after the same search, or the restarted one wins by the restarts alone)
    i_best = min(range(len(fits)), key=lambda i: fits[i][1].cost)
    lead = lm[fits[i_best][0]]
    for i, (name, res) in enumerate(fits):
        if i != i_best and lm[name] < TIED * lead:
            continue
        if _rho(res, sigma) > RHO_OK:
            res = _restart(name, res, setting, sigma)
        # still short of the noise, though it explains a share worth naming: the
        # baseline's friction basin? (the search costs a few refits)
        if _rho(res, sigma) > RHO_OK and _share(ssr0, res.cost, n, sigma) >= EXPLAIN_MIN:
            tr = time.perf_counter()
            res = _friction_restart(name, res, setting)
            setting.timings[f"friction_restart_{rnd + 1}_{name}"] = time.perf_counter() - tr
        fits[i] = (name, res)
        sigma = _lowered(sigma, res, ssr0, recs)
    return fits, sigma


def _lowered(sigma, res, ssr0, recs):
    """The noise floor `sigma` lowered to the estimate from the residual of `res` when
    that fit is better than the current one (cost `ssr0`): a better fit gives a less
    biased estimate, and a failed one (a refit that diverged, whose residual can be
    flat) none."""
    if not res.cost < ssr0:
        return sigma
    new = _noise(res, recs)
    return min(sigma, new) if new > 0 else sigma


#: factors applied to an effect's fitted parameters to restart a refit that stopped in a
#: local minimum (linear parameters; log parameters get RESTART_LOG)
RESTART_LINEAR = (2.0, 0.5)
RESTART_LOG = (3.0, 1.0 / 3.0)


def _restart(name, res, setting: Setting, sigma):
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
        shown = ", ".join(f"{f}={float(v):.3g}" for f, v in kw.items())
        setting.log(f"restart {name} from {shown}")
        r2 = setting.refit(model, res.names)
        if r2 is None:
            continue
        setting.log(f"  rmse {r2.rmse_total:.3g} m (was {best.rmse_total:.3g} m)")
        if r2.cost < best.cost:
            best = r2
        if _rho(best, sigma) <= RHO_OK:
            break
    return best


def _friction_restart(name, res, setting: Setting):
    """The identification's friction stage again, with the effect in: starts of the
    friction parameters drawn over the search box (the refit's other values held) are
    screened by simulation on the stepping runs' first cycles, the best refined (rounds
    of :func:`idm_jax._stage._stage`), continued on the whole runs, and then every
    parameter of the refit is refitted from there; the better fit is kept.

    The baseline was identified with the effect missing, and its friction parameters
    took up what they could of it: a refit started there can stay in that basin (the
    exam's inclined track on the full plan: 1.24x the noise, against 1.00x from the
    device's own values)."""
    stepping = [r for r in setting.recs if r.experiment == "stepping"]
    fric = [f for f in res.names if f in FRICTION]
    if not stepping or not fric:
        return res
    setting.log(f"{name}: the friction parameters searched again with it in")
    model = res.model
    starts = draw(
        fric,
        N_STARTS,
        np.random.default_rng(0),
        model.params.to_floats(),
        voltage_scale(setting.recs),
    )
    short = [shorten(r, SCREEN_CYCLES) for r in stepping]
    whole = stepping if any(len(a) < len(b) for a, b in zip(short, stepping)) else None
    top, _ = _stage(
        f"friction with {name}",
        model,
        short,
        fric,
        starts,
        sources=["auto"],
        refine=REFINE,
        max_steps=setting.max_steps,
        progress=setting.progress,
        scale_d33=False,
        solver=default_solver(),
        ahead=Ahead([]),
        screened_drive=Pending(),
        chi2_tol=STAGE_CHI2_TOL,
        whole=whole,
    )
    again = setting.refit(IDM(model.params.replace(**top.values), model.effects), res.names)
    if again is None:
        return res
    setting.log(f"  rmse {again.rmse_total:.3g} m (was {res.rmse_total:.3g} m)")
    return again if again.cost < res.cost else res


def _eliminate(base, current, accepted, setting: Setting):
    """Refit the selected model without each accepted effect in turn (from the selected
    fit's values); drop the one whose removal costs least if that costs less than
    :data:`DBIC_MIN` in BIC. The survivors are ordered by what removing them costs
    (most needed first)."""
    n = setting.n
    k_full = len(current.names)
    b_full = bic(current.cost, n, k_full)
    cost_of = {}
    reduced = {}
    for st in accepted:
        effs = tuple(e for e in current.model.effects if e.name != st.effect)
        model = IDM(current.model.params, effs)
        free = [f for f in current.names if not f.startswith(st.effect + ".")]
        tr = time.perf_counter()
        res = setting.refit(model, free)
        setting.timings[f"without_{st.effect}"] = time.perf_counter() - tr
        if res is None:
            continue
        cost_of[st.effect] = bic(res.cost, n, len(res.names)) - b_full
        reduced[st.effect] = res
        setting.log(
            f"without {st.effect}: rmse {res.rmse_total:.3g} m, BIC +{cost_of[st.effect]:.1f}"
        )
    if cost_of:
        weakest = min(cost_of, key=cost_of.get)
        if cost_of[weakest] < DBIC_MIN:
            setting.log(f"{weakest} is not needed once the others are in: dropped")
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


def _swap(base, current, accepted, steps, setting: Setting):
    """With two or more effects in, revisit each accepted effect that had
    `alternatives` (refits of its round as good by BIC): the choice was made with the
    later effects still missing from the model, and their residual can tip a tie
    between effects these records hardly tell apart (a lag before the PE or one after
    the sensor). Each alternative replaces the effect in the selected model (from its
    own round's refit values) and is refitted; the better by BIC is kept."""
    n = setting.n
    b_cur = bic(current.cost, n, len(current.names))
    for i, st in enumerate(list(accepted)):
        for alt, _ in st.alternatives:
            if any(a.effect == alt for a in accepted):
                continue
            refit = next((s for s in steps if s.effect == alt and s.accepted), None)
            if refit is None:
                continue
            eff = next(e for e in refit.fit.model.effects if e.name == alt)
            effs = tuple(eff if e.name == st.effect else e for e in current.model.effects)
            free = [f for f in current.names if not f.startswith(st.effect + ".")]
            free += [f"{alt}.{f}" for f in fit_fields(type(eff))]
            setting.log(f"{st.effect} or {alt} with the others in: refit with {alt}")
            tr = time.perf_counter()
            res = setting.refit(IDM(current.model.params, effs), free)
            setting.timings[f"swap_{st.effect}_{alt}"] = time.perf_counter() - tr
            if res is None:
                continue
            b_new = bic(res.cost, n, len(res.names))
            setting.log(f"  {alt}: rmse {res.rmse_total:.3g} m, BIC {b_new - b_cur:+.1f}")
            if b_new >= b_cur:
                continue
            b_base = bic(base.cost, n, len(base.names))
            new = dataclasses.replace(
                refit,
                fit=res,
                delta_bic=b_new - b_base,
                reason=f"accepted: fits better than {st.effect} with the other effect(s) in",
                alternatives=[(st.effect, b_cur - b_base)],
            )
            st.accepted = False
            st.reason = f"replaced by {alt}: it fits better with the other effect(s) in"
            steps.append(new)
            accepted[i] = new
            current, b_cur = res, b_new
            break
    return current, accepted
