r"""Name: which effect of the library explains the residual.

At the current fit (first the paper's model) every candidate effect is tested by a
*score* (Lagrange-multiplier) test, which needs no fit of the extended model: with $r$
the residual, $J_b$ the Jacobian of the fitted parameters and $J_e$ the derivative of
the prediction with respect to the effect's parameters at their null value,

$$LM = \frac{\| P_{\tilde J_e}\, r \|^2}{\hat\sigma^2},\qquad
  \tilde J_e = (I - P_{J_b})\, J_e ,$$

the residual energy that one Gauss-Newton step of the extended model would remove,
in units of the noise variance (asymptotically $\chi^2_q$ under the null). $J_e$ is a
finite difference from the null value to the effect's `probe` value, computed for
all candidates with one compiled "super-model" that holds every effect at its null
value (so the ten probes share one compilation). An effect whose response is far
from linear in a shape parameter (a resonance: `probe_shapes`) is tested at each of
its shapes and started from the best. The top candidates are refitted
(the baseline parameters and the effect's together, started at the Gauss-Newton step)
and judged by BIC and by the error on held-out recordings (leave one recording out,
by a Gauss-Newton step from the optimum).
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from scipy import stats

from .. import effects as E
from .._model import IDM
from .._simulate import SimulationError
from ..fit._problem import offset_columns, predict as predict, predict_many
from ..fit._stats import bic as bic, loo_ssr as loo_ssr


def fit_fields(cls) -> tuple[str, ...]:
    """The effect fields freed in a refit (`fit_fields` ClassVar, else its probes)."""
    return tuple(cls.fit_fields or cls.probe)


def _super_model(model: IDM, candidates) -> IDM:
    """`model` plus every candidate at its null value: one structure (one compilation)
    for all the probes and scans of a round."""
    return IDM(model.params, tuple(model.effects) + tuple(E.null_effect(c) for c in candidates))


def _with_effect(sup: IDM, model: IDM, candidates, name: str, values: dict) -> IDM:
    """The super-model with candidate `name`'s fields set to `values`."""
    j = len(model.effects) + list(candidates).index(name)
    eff = sup.effects[j]
    for field, val in values.items():
        # dtype given: a weakly typed leaf would make jit compile the model again
        eff = eqx.tree_at(lambda e: getattr(e, field), eff, jnp.asarray(float(val), dtype=float))
    return eqx.tree_at(lambda mm: mm.effects[j], sup, eff)


def fitted_mask(recordings) -> np.ndarray:
    """The samples the fits see (:meth:`~idm_jax.io.Recording.fit_weights`), stacked."""
    return np.concatenate([r.fit_weights() > 0 for r in recordings])


def prediction_ssr(model: IDM, recordings) -> float:
    """Sum of squared residuals [m^2] of the model's predictions (inf if a solve fails),
    each recording's unknown sensor zero (`Recording.sensor_offset`) solved for as the
    fits do."""
    pred = predict(model, recordings)
    if pred is None:
        return math.inf
    v = 0.0
    for p, rec in zip(pred, recordings):
        seen = rec.fit_weights() > 0  # the samples a fit sees (fit_split, role)
        r = np.asarray(p - rec.x, float)[seen]
        N = offset_columns([rec])[seen]
        if N.shape[1] and np.all(np.isfinite(r)):
            r = r - N @ np.linalg.lstsq(N, r, rcond=None)[0]
        v += float(np.sum(r**2))
    return v if np.isfinite(v) else math.inf


@dataclasses.dataclass
class ProbeColumns:
    """A candidate's score-test columns: d(prediction)/d(field) for `fields`, taken at
    the effect's `shape` (its other fields' values; empty: their defaults)."""

    fields: tuple[str, ...]
    J: np.ndarray  # (samples seen, len(fields))
    shape: dict = dataclasses.field(default_factory=dict)


def _shapes(name: str) -> tuple[dict, ...]:
    """The shapes at which candidate `name` is probed: its default, then `probe_shapes`."""
    return ({},) + tuple(E.get_effect(name).probe_shapes)


def probe_columns(model: IDM, candidates, recordings, progress=None, config=None) -> dict:
    """d(prediction)/d(effect parameter) at the null value, by a finite difference to
    the effect's probe, for every candidate: at its default shape and at each of its
    `probe_shapes` (one compiled super-model for all, its probes solved as one vmapped
    batch, :func:`idm_jax.fit._problem.predict_many`; solved with `config`, default
    :func:`idm_jax.simulate`'s).

    **Returns:** candidate -> list of :class:`ProbeColumns`, the default shape first.
    """
    sup = _super_model(model, candidates)
    jobs = [  # (candidate, its shape's index, the probed field, the probed model)
        (c, k, field, _with_effect(sup, model, candidates, c, {**shape, field: val}))
        for c in candidates
        for k, shape in enumerate(_shapes(c))
        for field, val in E.get_effect(c).probe.items()
    ]
    # the null model and every probe in one vmapped solve per recording
    preds = predict_many([sup] + [j[3] for j in jobs], recordings, config)
    if preds[0] is None:
        raise SimulationError("the current model cannot be simulated for the score tests")
    seen = fitted_mask(recordings)
    base = np.concatenate(preds[0])[seen]
    cols, pending = {}, {}
    for (c, k, field, _), p in zip(jobs, preds[1:]):
        if p is not None:  # a probe whose solve failed leaves its column out
            val = float(E.get_effect(c).probe[field])
            fields, J = pending.setdefault((c, k), ([], []))
            fields.append(field)
            J.append((np.concatenate(p)[seen] - base) / val)
    for c in candidates:
        variants = [
            ProbeColumns(tuple(pending[c, k][0]), np.stack(pending[c, k][1], axis=1), dict(shape))
            for k, shape in enumerate(_shapes(c))
            if (c, k) in pending
        ]
        if variants:
            cols[c] = variants
    if progress:
        progress(f"score test columns: {len(jobs)} probes of {len(candidates)} candidates")
    return cols


def _orth(J, rcond=1e-9):
    """Orthonormal basis of the column space of J (columns normalised first)."""
    if J.size == 0:
        return np.zeros((J.shape[0], 0))
    nrm = np.linalg.norm(J, axis=0)
    keep = nrm > 0
    if not keep.any():
        return np.zeros((J.shape[0], 0))
    U, s, _ = np.linalg.svd(J[:, keep] / nrm[keep], full_matrices=False)
    return U[:, s > rcond * s[0]]


@dataclasses.dataclass
class Score:
    """A candidate's score test at the current fit."""

    effect: str
    lm: float  # LM statistic (noise-variance units)
    df: int
    log10_p: float
    z: float  # Wilson-Hilferty normal score of LM (finite where p underflows)
    explained: float  # share of the excess residual energy one GN step would remove
    step: dict  # Gauss-Newton estimate of the effect's parameters (its shape's included)
    shape: dict = dataclasses.field(default_factory=dict)  # the probe shape tested


def _score_one(c, col: ProbeColumns, Q, r, sigma, excess) -> Score | None:
    """The score test of one candidate at one probe shape."""
    Jt = col.J - Q @ (Q.T @ col.J)
    U = _orth(Jt)
    if U.shape[1] == 0:
        return None
    proj = U.T @ r
    red = float(proj @ proj)
    lm = red / sigma**2
    df = U.shape[1]
    lp = float(stats.chi2.logsf(lm, df) / math.log(10))
    wh = 2.0 / (9.0 * df)
    z = float(((lm / df) ** (1.0 / 3.0) - (1.0 - wh)) / math.sqrt(wh))
    delta = np.linalg.lstsq(Jt, -r, rcond=None)[0]
    null = E.get_effect(c)()
    step = {f: float(getattr(null, f)) + float(d) for f, d in zip(col.fields, delta)}
    return Score(
        effect=c,
        lm=lm,
        df=df,
        log10_p=lp,
        z=z,
        explained=red / max(excess, red),
        step={**col.shape, **step},
        shape=dict(col.shape),
    )


def score_tests(fitres, recordings, cols: dict, sigma: float) -> list[Score]:
    """Score test of every candidate (module docstring), best first. A candidate with
    several probe shapes is tested at each and represented by the best; its ranking
    pays ``2 ln(shapes)`` for the choice (the best of k tests of nothing is larger)."""
    seen = fitted_mask(recordings)  # the Jacobian's and the columns' rows
    r = np.concatenate([fitres.residuals[rec.name] for rec in recordings])[seen]
    n = r.size
    # the baseline's directions: its parameters' and the sensor offsets' it solved for
    Q = _orth(np.hstack([np.asarray(fitres.jacobian), offset_columns(recordings)[seen]]))
    excess = max(float(r @ r) - n * sigma**2, 1e-300)  # share at most 1 below the noise
    out, choice = [], {}
    for c, variants in cols.items():
        tested = [s for s in (_score_one(c, v, Q, r, sigma, excess) for v in variants) if s]
        if tested:
            out.append(max(tested, key=lambda s: s.lm - s.df * math.log(n)))
            choice[c] = 2.0 * math.log(len(tested))
    # Rank by the BIC gain the one-step extended model promises (LM - df ln n): for the
    # huge statistics of a strong effect a p-value (or z) would favour more parameters.
    out.sort(key=lambda s: -(s.lm - s.df * math.log(n) - choice[s.effect]))
    return out


def start_effect(name: str, step: dict):
    """The effect at the score test's Gauss-Newton estimate, kept inside its domain."""
    cls = E.get_effect(name)
    kw = {}
    for f, v in step.items():
        transform, typical = cls.param_info.get(f, ("linear", 1.0))
        probe = float(cls.probe.get(f, typical))
        if transform == "log":
            v = v if np.isfinite(v) and v > 0 else probe
            v = float(np.clip(v, probe / 30, probe * 30))
        else:
            lim = 20 * abs(typical)
            v = float(np.clip(v, -lim, lim)) if np.isfinite(v) else 0.0
            if v == 0.0:
                v = 0.1 * probe  # a linear parameter at exactly 0 is fine, but nudge it
        kw[f] = v
    return cls(**kw)


#: multiples of an effect parameter's typical scale scanned for a refit's start
#: (linear parameters: both signs; log parameters: a factor 3 apart)
SCAN_LINEAR = (-10.0, -3.0, -1.0, -0.3, 0.3, 1.0, 3.0, 10.0)
SCAN_LOG = (0.1, 0.3, 1.0, 3.0, 10.0)
#: multiples of the typical scale scanned for an effect's shape parameters (a time
#: constant: 2 ms to 2 s for creep's typical 20 ms)
SCAN_SHAPE = (0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0)


def scan_start(model: IDM, candidates, name: str, step: dict, recordings, shape=None):
    """A start for the refit with effect `name` that does not trust the score test's
    Gauss-Newton step alone: far from the null value the linearisation can miss badly
    (even in sign, when effects are confounded). The effect's main parameter (its
    first fit field) is scanned over :data:`SCAN_LINEAR` / :data:`SCAN_LOG` times
    its typical scale, the other parameters held (the baseline at the current fit,
    the effect's other fields at the GN step), by simulation only with the round's
    compiled super-model; the GN start is kept unless a scanned value fits better.
    The effect's other log-scaled fields (a time constant) are scanned over decades,
    except those of the probe `shape` its score test chose (:class:`Score`'s): a
    coordinate scan of a resonance's frequency and damping at a wrong amplitude lands
    in a poor basin. Instead its other probe shapes (and its default one) are tried at
    the scanned strength, and the strength scanned again at a better one.

    **Returns:** the effect at its start values.
    """
    cls = E.get_effect(name)
    gn = start_effect(name, step)
    fields = fit_fields(cls)
    sup = _super_model(model, candidates)

    def ssr(values):
        return prediction_ssr(_with_effect(sup, model, candidates, name, values), recordings)

    base = {f: float(getattr(gn, f)) for f in fields}
    best, best_ssr = base, ssr(base)

    def scan(field, multiples):
        nonlocal best, best_ssr
        typical = cls.param_info.get(field, ("linear", 1.0))[1]
        for m in multiples:
            vals = dict(best, **{field: m * typical})
            s = ssr(vals)
            if s < best_ssr:
                best, best_ssr = vals, s

    main = fields[0]
    main_scan = SCAN_LOG if cls.param_info.get(main, ("linear",))[0] == "log" else SCAN_LINEAR
    scan(main, main_scan)
    # a time constant or another shape parameter of the effect (creep's tau_c): over
    # decades, then the strength again at the best one (the GN step knows neither)
    chosen = shape or {}
    shapes = [
        f for f in fields[1:] if cls.param_info.get(f, ("linear",))[0] == "log" and f not in chosen
    ]
    for f in shapes:
        scan(f, SCAN_SHAPE)
    if shapes:
        scan(main, main_scan)
    # The other probe shapes at the scanned strength: the score test ranks them by their
    # slopes at the null value, where a lag of first and one of second order look
    # alike; and a refit started on the first-order branch cannot leave it (k2 has no
    # gradient there)
    if cls.probe_shapes:
        null = cls()
        keys = sorted({k for s in cls.probe_shapes for k in s})
        before = best
        for s in ({k: float(getattr(null, k)) for k in keys},) + tuple(cls.probe_shapes):
            if all(math.isclose(best[k], float(v)) for k, v in s.items()):
                continue  # the shape it is at
            vals = dict(best, **{k: float(v) for k, v in s.items()})
            cost = ssr(vals)
            if cost < best_ssr:
                best, best_ssr = vals, cost
        if best is not before:
            scan(main, main_scan)
    kw = {f: float(getattr(gn, f)) for f in step}
    kw.update(best)
    return cls(**kw)
