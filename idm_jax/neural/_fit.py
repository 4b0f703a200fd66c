r"""Fit a learned term jointly with the paper's parameters, and choose where it acts.

**Why Levenberg-Marquardt and not Adam.** :func:`idm_jax.simulate`'s reverse-mode
gradient is assembled from one forward-mode jvp per differentiated scalar (diffrax's
reverse adjoints are wrong on this model, see docs/performance.md, "Gradients"), so the
gradient of a loss costs as much as the whole Jacobian of the residual, and a vmapped
batch of ~150 jvps costs only ~3x one of them. With the Jacobian in hand, Gauss-Newton steps beat
first-order ones by far: the fit is the regularised least-squares problem

$$\min_{\theta, w}\ \sum_i \lVert \hat x_i(\theta, w) - x_i \rVert^2
   + \lambda_w \lVert w \rVert^2 + \lambda_\theta \lVert \theta - \theta_0 \rVert^2 ,$$

solved by the fitting layer's Levenberg-Marquardt (optimistix's, along a direction
matrix: :func:`idm_jax.fit._solve.solve_along`). The L2 penalty on the MLP's weights
keeps the term near zero where the data do not ask for it; the weak prior on the
physical parameters (log-relative, around the baseline refit $\theta_0$) stops the term
and the friction law from trading a Coulomb level for a learned ``sign(v)`` force. Both
weights are set relative to the noise energy $n\sigma^2$.

**One compiled super-model.** The four placements are four terms of one model, each
with its last layer at zero (so each is exactly zero until it is fitted). The baseline
refit on the training recordings, the score test that ranks the placements (one
Jacobian with respect to every last layer), and the fit of each placement (LM along
that placement's weights and the physical parameters only, the direction matrix
padded to one shape) all reuse the same compiled programs (the score test's Jacobian,
the solver's start and step), also across cases with the same sample counts.

**Evidence.** :func:`close_gap` ranks the placements by the score test, fits the best
ones and keeps the one with the lowest error on the held-out recording (near-ties,
within 3 %, go to the lowest BIC: :func:`choose`).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time

import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from .._errors import IDMError
from .._model import IDM
from .._simulate import simulate
from ..fit import RESIDUAL_SCALE
from ..fit._stats import bic
from ..io import Recording
from ._fit_problem import (
    FAILED as FAILED,
    SIGNED as SIGNED,
    _heldout_residuals as _heldout_residuals,
    _jacobian as _jacobian,
    _lm as _lm,
    _Problem as _Problem,
    _problem as _problem,
    _residuals as _residuals,
    _split as _split,
)
from ._term import PLACEMENTS, AbstractNeuralTerm, input_stats, make_term

#: physical parameters refitted with the term (minus those the case fixes)
JOINT_FREE = ("d33", "alpha", "beta", "gamma", "mu_s", "mu_k", "sigma0")


class NeuralError(IDMError, ValueError):
    """A neural fit was set up wrongly (no stepping recording, bad placement, ...)."""


@dataclasses.dataclass
class NeuralFit:
    """A fitted universal differential equation at one placement (errors in metres)."""

    placement: str
    model: IDM  # the paper's model (and base effects) with the learned term last
    term: AbstractNeuralTerm
    values: dict[str, float]  # refitted physical parameters
    rmse_train: float
    rmse_heldout: float
    rmse: dict[str, float]  # per recording (train and held out)
    residuals: dict[str, np.ndarray]
    predictions: dict[str, np.ndarray]
    n_data: int
    df: float  # effective number of parameters, tr J (J^T J + Lambda)^-1 J^T
    bic: float
    lm_steps: int
    time_s: float
    score: float = math.nan  # the placement's score-test statistic (noise units)
    kind: str = "mlp"  # "mlp": the MLP term; "symbolic": its formula refitted as a term


def _stepping(recs, what):
    recs = [recs] if isinstance(recs, Recording) else list(recs)
    bad = [r.name for r in recs if r.experiment != "stepping"]
    if bad:
        raise NeuralError(
            f"{what}: the learned term is fitted to stepping recordings "
            f"(the main body free on its track); {bad} are not"
        )
    return recs


def trajectories(model: IDM, recs):
    """(trajectory, params) of `model` at every recording's samples."""
    return [
        (simulate(model, r.waveform(), r.cycles(), ts=r.t - r.t[0]), model.params) for r in recs
    ]


def evaluate_fit(
    prob,
    hprob,
    yf,
    rf,
    Jf,
    E,
    train,
    heldout,
    free,
    lam_p,
    lam_w,
    *,
    placement,
    term_index,
    nsteps,
    t0,
    score=math.nan,
    kind="mlp",
) -> NeuralFit:
    """The :class:`NeuralFit` at the LM solution `yf` of `prob` (residuals `rf`,
    Jacobian `Jf` along the rows of `E`): errors on the training and held-out
    recordings, effective degrees of freedom, BIC. `term_index`: which of the
    problem's terms to keep (``None``: the model as it is)."""
    n = sum(len(r) for r in train)
    k = len(free)
    fm = prob.to_model(yf)
    if term_index is not None:
        i0 = len(fm.effects) - prob.n_terms
        fm = IDM(fm.params, tuple(fm.effects[:i0]) + (fm.effects[i0 + term_index],))
    res = _split(rf[:n], train)
    res.update(_heldout_residuals(hprob, yf, heldout))
    rmse = {nm: float(np.sqrt(np.mean(e**2))) for nm, e in res.items()}
    rtr = np.concatenate([res[rec.name] for rec in train])
    rmse_tr = float(np.sqrt(np.mean(rtr**2)))
    rmse_h = (
        float(np.sqrt(np.mean(np.concatenate([res[rec.name] for rec in heldout]) ** 2)))
        if heldout
        else math.nan
    )
    live = np.any(np.asarray(E) != 0, axis=1)
    Jd = Jf[:n, live]
    pen = np.array([lam_p] * k + [lam_w] * (int(live.sum()) - k))
    A = Jd.T @ Jd
    df = float(np.trace(np.linalg.pinv(A + np.diag(pen)) @ A))
    ssr = float(rtr @ rtr)
    b = bic(ssr, n, df)  # df: the effective degrees of freedom
    preds = {rec.name: res[rec.name] + rec.x for rec in train + heldout}
    return NeuralFit(
        placement=placement,
        model=fm,
        term=fm.effects[-1],
        values={f: float(getattr(fm.params, f)) for f in free},
        rmse_train=rmse_tr,
        rmse_heldout=rmse_h,
        rmse=rmse,
        residuals=res,
        predictions=preds,
        n_data=n,
        df=df,
        bic=b,
        lm_steps=nsteps,
        time_s=time.perf_counter() - t0,
        score=score,
        kind=kind,
    )


@dataclasses.dataclass
class GapFit:
    """Everything :func:`fit_gap` did: the baseline refit, the scores, the fits."""

    baseline_rmse_train: float
    baseline_rmse_heldout: float
    baseline_values: dict[str, float]
    scores: dict[str, float]  # placement -> score statistic (noise-variance units)
    fits: dict[str, NeuralFit]
    best: NeuralFit | None
    train: list
    heldout: list
    noise: float
    time_s: float


def fit_gap(
    model: IDM,
    train,
    heldout,
    *,
    placements=PLACEMENTS,
    free=JOINT_FREE,
    noise: float = 3e-9,
    lam_rel: float = 1e-3,
    prior_rel: float = 1.0,
    width: int | None = None,
    depth: int = 1,
    top: int = 2,
    baseline_steps: int = 10,
    steps: int = 24,
    seed: int = 0,
    init: str = "axis",
    progress: bool = False,
) -> GapFit:
    """Refit the baseline on `train`, rank the placements, fit the best, validate.

    **Arguments:**

    - `model`: the current model (e.g. the diagnosis' baseline fit), an :class:`IDM`.
    - `train`, `heldout`: stepping recordings to fit / to validate on (never fitted).
    - `placements`: candidates (:data:`PLACEMENTS`); `top`: how many are fitted (the
      best by score test).
    - `noise`: the noise floor [m]. The weight penalty is ``lam_rel * n * noise**2`` of
      residual energy per unit squared weight; the physical prior costs ``n * noise**2``
      for a log-relative change of `prior_rel`.
    - `width`, `depth`: each MLP's size; `steps`: LM steps per placement.

    **Returns:** a :class:`GapFit` (``.best`` the placement with the lowest held-out
    error, ties within :data:`HELDOUT_TIE` broken by BIC; the lowest BIC without a
    held-out recording; see :func:`choose`).
    """
    t0 = time.perf_counter()
    train = _stepping(train, "train")
    heldout = _stepping(heldout, "heldout") if heldout else []
    if not train:
        raise NeuralError("no training recording: pass at least one stepping recording")
    bad = [p for p in placements if p not in PLACEMENTS]
    if bad:
        raise NeuralError(f"unknown placement(s) {bad}: use {PLACEMENTS}")
    placements = tuple(p for p in PLACEMENTS if p in placements)

    def log(m):
        if progress:
            sys.stderr.write(f"[neural {time.perf_counter() - t0:6.1f} s] {m}\n")
            sys.stderr.flush()

    base = IDM(model.params, tuple(model.effects))
    span = max(float(r.t[-1] - r.t[0]) for r in train + heldout)
    trajs = trajectories(base, train)
    terms = []
    for i, pl in enumerate(placements):
        c, s = input_stats(pl, trajs, span)
        terms.append(make_term(pl, c, s, width=width, depth=depth, seed=seed + i, init=init))
    sup = IDM(base.params, tuple(base.effects) + tuple(terms))
    n = sum(len(r) for r in train)
    s2 = (noise / RESIDUAL_SCALE) ** 2
    lam_w, lam_p = lam_rel * n * s2, n * s2 / prior_rel**2
    free = tuple(free)
    k = len(free)
    sizes = [int(ravel_pytree(t.weights)[0].size) for t in terms]
    offs = np.concatenate([[k], k + np.cumsum(sizes)])
    lasts = [int(t.mlp.layers[-1].weight.size + t.mlp.layers[-1].bias.size) for t in terms]
    N = k + sum(sizes)
    y0 = jnp.concatenate([jnp.zeros(k)] + [ravel_pytree(t.weights)[0] for t in terms])
    eye = np.eye(N)
    # the score test's directions: the physical parameters and every last layer
    score_rows = list(range(k)) + [
        j for i in range(len(terms)) for j in range(offs[i + 1] - lasts[i], offs[i + 1])
    ]
    # every Jacobian (baseline refit, score test, each placement's fit) has the same
    # number of directions (zero rows pad), so one compiled Jacobian serves them all
    n_fit = max(k + max(sizes), len(score_rows))

    def pad(rows):
        rows = [np.asarray(r) for r in rows]
        return jnp.asarray(np.vstack(rows + [np.zeros(N)] * (n_fit - len(rows))))

    E_score = pad(eye[score_rows])
    E_phys = pad(eye[:k])

    def E_place(i):
        return pad([eye[j] for j in range(k)] + [eye[j] for j in range(offs[i], offs[i + 1])])

    # 1. the baseline refitted on the training recordings only
    prob = _problem(sup, train, free, len(terms), lam_w)
    log(f"baseline refit on {len(train)} training recording(s), {n} samples")
    y, r, J, _ = _lm(y0, E_phys, prob, baseline_steps, log, label="baseline")
    base_fit = prob.to_model(y)
    hprob = _problem(sup, heldout, free, len(terms), 0.0) if heldout else None

    def held(y_):
        return _heldout_residuals(hprob, y_, heldout)

    rt = r[:n] * RESIDUAL_SCALE
    b_train = float(np.sqrt(np.mean(rt**2)))
    hb = held(y)
    b_held = float(np.sqrt(np.mean(np.concatenate(list(hb.values())) ** 2))) if hb else math.nan
    log(f"baseline: rmse train {b_train:.3g} m, held out {b_held:.3g} m")
    # 2. score test per placement at the refitted baseline
    Js = np.asarray(_jacobian(y, E_score, prob))[:n]
    Q = _orth(Js[:, :k])
    rd = r[:n]
    scores, j = {}, k
    for i, pl in enumerate(placements):
        Jp = Js[:, j : j + lasts[i]]
        j += lasts[i]
        Jt = Jp - Q @ (Q.T @ Jp)
        U = _orth(Jt)
        scores[pl] = float(np.sum((U.T @ rd) ** 2) / s2) if U.size else 0.0
    log("score tests: " + ", ".join(f"{p} {v:.3g}" for p, v in scores.items()))
    order = sorted(placements, key=lambda p: -scores[p])[: max(int(top), 1)]
    # 3. fit the best placements jointly with the physical parameters
    y_prior = y[:k]
    prob = _problem(sup, train, free, len(terms), lam_w, lam_p, y_prior)
    fits = {}
    for pl in order:
        tp = time.perf_counter()
        i = placements.index(pl)
        yf, rf, Jf, nsteps = _lm(y, E_place(i), prob, steps, log, label=pl)
        fits[pl] = f = evaluate_fit(
            prob,
            hprob,
            yf,
            rf,
            Jf,
            E_place(i),
            train,
            heldout,
            free,
            lam_p,
            lam_w,
            placement=pl,
            term_index=i,
            nsteps=nsteps,
            t0=tp,
            score=scores[pl],
        )
        rmse_tr, rmse_h, df = f.rmse_train, f.rmse_heldout, f.df
        log(f"{pl}: rmse train {rmse_tr:.3g} m, held out {rmse_h:.3g} m, df {df:.1f}")
    best = choose(fits.values(), bool(heldout))
    return GapFit(
        baseline_rmse_train=b_train,
        baseline_rmse_heldout=b_held,
        baseline_values={f: float(getattr(base_fit.params, f)) for f in free},
        scores=scores,
        fits=fits,
        best=best,
        train=train,
        heldout=heldout,
        noise=noise,
        time_s=time.perf_counter() - t0,
    )


#: candidates whose held-out RMSE is within this fraction of the lowest count as tied;
#: among them the lowest BIC (the better fit of the training data per effective
#: parameter) wins. (Backlash, seed 1: the weight force, 4.56 nm held out, df 20, and a
#: sensor correction, 4.60 nm, df 39: the held-out error alone cannot tell them apart.)
HELDOUT_TIE = 0.03


def choose(fits, heldout: bool = True):
    """The chosen fit: the lowest held-out RMSE, ties (within :data:`HELDOUT_TIE`)
    broken by BIC; without held-out data, the lowest BIC."""
    fits = [f for f in fits]
    if not fits:
        return None
    if not heldout:
        return min(fits, key=lambda f: f.bic)
    ok = [f for f in fits if math.isfinite(f.rmse_heldout)]
    if not ok:
        return min(fits, key=lambda f: f.bic)
    lo = min(f.rmse_heldout for f in ok)
    return min(
        (f for f in ok if f.rmse_heldout <= (1 + HELDOUT_TIE) * lo),
        key=lambda f: (f.bic, f.rmse_heldout),
    )


def _orth(J, rcond=1e-9):
    if J.size == 0:
        return np.zeros((J.shape[0], 0))
    nrm = np.linalg.norm(J, axis=0)
    keep = nrm > 0
    if not keep.any():
        return np.zeros((J.shape[0], 0))
    U, s, _ = np.linalg.svd(J[:, keep] / nrm[keep], full_matrices=False)
    return U[:, s > rcond * s[0]]
