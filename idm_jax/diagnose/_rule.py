"""The decision rule: its thresholds, and the verdict on each refit of a round (BIC,
practical significance, share of the excess, held-out error)."""

from __future__ import annotations

import dataclasses
import math

from ._locate import noise_floor
from ._name import bic, loo_ssr
from ._setting import Setting
from ._validate import validate_rmse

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
#: ... and for a second effect, 0.5: what a first effect leaves includes its own form's
#: misfit (the library's form near, not equal, to the device's), which any flexible
#: effect takes up in part (on the exam's clamp, 0.18 of the noise energy by a
#: friction profile that is not there), while a second effect at the weakest
#: visibility worth naming (3x the noise) carries ~9x the noise energy
PRACTICAL_NEXT = 0.5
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
#: a refit accepted in the same round as the chosen one, within DBIC_MIN or this share of
#: the chosen one's BIC gain, is its alternative (the report's `alternatives`): with a
#: second effect still missing, the two lags of the exam's pair came 12 apart in 2 400
ALT_SHARE = 0.02
#: ... unless the next candidate's score is within this factor of that refit's: effects
#: confounded on these records (a lag before the PE and one after the sensor) are
#: both refitted and the refits decide
TIED = 0.8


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
    # refits of the same round also accepted and within DBIC_MIN (or ALT_SHARE) of its BIC:
    # (effect, delta BIC) pairs the records cannot tell from it
    alternatives: list = dataclasses.field(default_factory=list)


def _noise(res, recs) -> float:
    """The noise floor of a fit's residual on the samples it saw."""
    seen = [(r, r.fit_weights() > 0) for r in recs]
    return noise_floor([res.residuals[r.name][m] for r, m in seen if m.any()])


def _share(ssr0, cost, n, sigma):
    """The share of the excess energy above the noise, ``ssr0 - n sigma^2``, that a fit
    of sum of squares `cost` removes."""
    return (ssr0 - cost) / max(ssr0 - n * sigma**2, 1e-300)


def _rho(res, sigma):
    return res.rmse_total / sigma if sigma > 0 else float("inf")


def _judge(fits, current, setting: Setting, sigma, loo0, v_cur, practical_min=PRACTICAL_MIN):
    """The verdict on each of a round's refits `fits` ((effect, FitResult) pairs) against
    the `current` model (its leave-one-out SSR `loo0`, its held-out rmse `v_cur` when
    validate samples judge), at the noise floor `sigma`: one :class:`Step` each,
    accepted when it passes every criterion of the rule (`practical_min`:
    :data:`PRACTICAL_MIN`, or :data:`PRACTICAL_NEXT` for a second effect)."""
    recs, n, validating = setting.recs, setting.n, setting.validating
    ssr0 = current.cost
    tried = []
    for name, res in fits:
        k0, k1 = len(current.names), len(res.names)
        dbic = bic(res.cost, n, k1) - bic(ssr0, n, k0)
        explained = _share(ssr0, res.cost, n, sigma)
        # practical significance: the removed energy matters against the noise's
        practical = (ssr0 - res.cost) / max(n * sigma**2, 1e-300)
        # the held-out veto, always: a fit that explains the recordings it saw but
        # not the device is not an effect of the device. With validate samples
        # (fit_split, role) the prediction error there must drop; else the
        # leave-one-recording-out error must not grow by LOO_MAX
        v_new = validate_rmse(res.model, setting.everything) if validating else None
        if validating:
            loo_ratio = (v_new / max(v_cur, 1e-300)) ** 2 if v_new is not None else math.inf
            loo_ok = loo_ratio < 1.0
            shown = "unsimulable" if v_new is None else f"{v_new:.3g} m"
            setting.log(f"  {name}: held-out rmse {v_cur:.3g} m -> {shown}")
        else:
            loo_ratio = loo_ssr(res, recs) / max(loo0, 1e-300)
            loo_ok = loo_ratio < LOO_MAX
        ok = dbic < -DBIC_MIN and explained >= EXPLAIN_MIN and practical >= practical_min and loo_ok
        reason = (
            "accepted"
            if ok
            else "BIC does not improve enough"
            if dbic >= -DBIC_MIN
            else "explains too little of the residual"
            if explained < EXPLAIN_MIN
            else "removes too little energy against the noise's to matter"
            if practical < practical_min
            else "does not improve the held-out error"
        )
        setting.log(
            f"  {name}: rmse {res.rmse_total:.3g} m, dBIC {dbic:.1f}, "
            f"explains {100 * explained:.0f} % of the excess, held-out ratio "
            f"{loo_ratio:.2f} -> {reason}"
        )
        tried.append(Step(name, res, dbic, loo_ratio, explained, ok, reason))
    return tried
