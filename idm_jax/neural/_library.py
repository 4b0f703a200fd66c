r"""The physics-library start: every column of the symbolic library, alone, at every
placement, ranked by a score test and refitted as a term of the vector field.

The MLP's formula (:mod:`idm_jax.neural._symbolic`) can only name what the MLP found.
At full size (3 training recordings, 8 cycles, 50 kHz) the main-body MLP of a quadratic
drag stalls after ~11 LM steps with a *linear* formula ($-18.7\,v$): the refit of that
formula cannot reach the ``v|v|`` the data hold (5.8x the noise held out).
A library column does not need the MLP. At the baseline refit $\theta_0$ (the physical
parameters fitted without a term), the Jacobian $J_\theta$ of the residual $r$ with
respect to the physical parameters and $j_c$ with respect to the coefficient of column
$c$ at placement $p$ give the score statistic (noise-variance units)

$$S_{p,c} = \frac{(\tilde j_c^\top r)^2}{\tilde j_c^\top \tilde j_c\ \sigma^2},\qquad
  \tilde j_c = (I - Q Q^\top)\, j_c ,\quad Q = \mathrm{orth}(J_\theta) ,$$

the drop in the residual energy, to first order, when that one coefficient is fitted
with the physical parameters. The best :data:`LIBRARY_TOP` columns are refitted by
Levenberg-Marquardt along $(\theta, c_{p,c})$ from $\theta_0$ and the linearised
coefficient $-\tilde j_c^\top r / \tilde j_c^\top \tilde j_c$. A saturation column
(``sign(delta)`` and its other widths ``sign(delta)@w``, :data:`SAT_WIDTHS`) counts as
one family: every width is refitted and the one that fits the training recordings best
is kept (the linearised score prefers the wide ones; the backlash, a play of ~1 % of
the compression's spread, needs a narrow one).

All four placements' symbolic terms sit in one super-model (as in
:func:`idm_jax.neural.fit_gap`), so the score Jacobian and every refit share two
compiled functions.
"""

from __future__ import annotations

import time

import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from .._model import IDM
from ..fit import RESIDUAL_SCALE
from ._describe import term_along
from ._fit import NeuralFit, _jacobian, _lm, _orth, _problem, _residuals, evaluate_fit, trajectories
from ._symbolic import SYMBOLIC_CLASSES, library_columns, make_symbolic_term
from ._term import PLACEMENTS, input_stats

#: how many (placement, column) pairs the scan refits (the best by score)
LIBRARY_TOP = 4
#: columns never scanned alone: the constant (a bias the physical parameters absorb),
#: and the sin/cos pair (its frequency comes from a learned term's spectrum)
LIBRARY_SKIP = ("1", "sin", "cos")


def _zero_term(placement, model, train, span, trajs):
    """The placement's symbolic term with every library column at zero, its inputs'
    centres (means along the training trajectories) and spreads, and each column's
    spread along them (the coefficient's scale)."""
    _, spread = input_stats(placement, trajs, span)
    names = SYMBOLIC_CLASSES[placement].input_names
    probe = make_symbolic_term(placement, {}, np.zeros(len(names)), spread, {})
    U = term_along(model, probe, train, trajs)[0]  # the shared baseline trajectories
    center = np.mean(U, axis=1)
    center[list(names).index("t")] = span / 2  # t as input_stats maps it
    cols = library_columns(names, U, center, np.asarray(spread))
    col_std = {n: float(np.std(c)) for n, c in cols.items()}
    return make_symbolic_term(placement, {}, center, spread, col_std)


def library_scan(
    model: IDM,
    train,
    heldout,
    *,
    free,
    noise: float,
    placements=PLACEMENTS,
    top: int = LIBRARY_TOP,
    steps: int = 30,
    pairs=None,
    log=None,
) -> tuple[dict[tuple[str, str], float], list[NeuralFit]]:
    """Score every library column at every placement at `model` (the baseline refit
    on `train`), refit the best `top` as one-column symbolic terms jointly with the
    physical parameters `free`, validate each on `heldout` (`pairs`: refit these
    (placement, column) pairs instead of the best `top`).

    **Returns:** (scores: (placement, column) -> score statistic in noise-variance
    units, fits: a :class:`NeuralFit` per refit, ``kind="symbolic"``).
    """
    t0 = time.perf_counter()
    span = max(float(r.t[-1] - r.t[0]) for r in list(train) + list(heldout))
    trajs = trajectories(model, train)  # the baseline's, shared by the four placements
    terms = [_zero_term(pl, model, train, span, trajs) for pl in placements]
    for pc in pairs or ():
        known = (
            {c for c in terms[placements.index(pc[0])].columns if c not in LIBRARY_SKIP}
            if pc[0] in placements
            else set()
        )
        if pc[1] not in known:
            raise ValueError(
                f"library_scan: no column {pc[1]!r} at placement {pc[0]!r} to refit; "
                + (
                    f"its columns: {', '.join(sorted(known))}"
                    if known
                    else f"scanned placements: {', '.join(placements)}"
                )
            )
    sup = IDM(model.params, tuple(model.effects) + tuple(terms))
    free = tuple(free)
    k = len(free)
    sizes = [int(ravel_pytree(t.weights)[0].size) for t in terms]
    offs = np.concatenate([[k], k + np.cumsum(sizes)])
    N = int(offs[-1])
    prob = _problem(sup, train, free, len(terms), 0.0)
    hprob = _problem(sup, heldout, free, len(terms), 0.0) if heldout else None
    n = sum(len(r) for r in train)
    s2 = (noise / RESIDUAL_SCALE) ** 2
    y0 = jnp.zeros(N)
    # 1. the score test of every column (one Jacobian along all of them)
    idx = [
        (i, j, nm)
        for i, t in enumerate(terms)
        for j, nm in enumerate(t.columns)
        if nm not in LIBRARY_SKIP
    ]
    rows = list(range(k)) + [int(offs[i]) + j for i, j, _ in idx]
    E = np.zeros((len(rows), N))
    E[np.arange(len(rows)), rows] = 1.0
    J = np.asarray(_jacobian(y0, jnp.asarray(E), prob))[:n]
    r = np.asarray(_residuals(y0, prob))[:n]
    Q = _orth(J[:, :k])
    scores, coef = {}, {}
    for c, (i, j, nm) in enumerate(idx):
        jc = J[:, k + c]
        jt = jc - Q @ (Q.T @ jc)
        jj = float(jt @ jt)
        key = (placements[i], nm)
        if jj <= 0 or not np.isfinite(jj):
            scores[key], coef[key] = 0.0, 0.0
            continue
        g = float(jt @ r)
        scores[key], coef[key] = g * g / jj / s2, -g / jj

    # the best `top` families: a column and its other widths (sign(delta), sign(delta)@w:
    # nearly collinear; the linearised score prefers the wide ones, the data the width
    # of the play) count as one; every width of a family is refitted and the one that
    # fits the training recordings best is kept (the width is fitted, not chosen on the
    # held-out recording)
    def family(pc):
        return pc[0], pc[1].split("@")[0]

    fams = []
    for pc in sorted(scores, key=lambda kk: -scores[kk]):
        if family(pc) not in fams:
            fams.append(family(pc))
    fams = fams[: max(int(top), 0)]
    order = [
        pc for f in fams for pc in sorted(scores, key=lambda kk: -scores[kk]) if family(pc) == f
    ]
    starts = {}
    if pairs is not None:  # refit these (placement, column[, start coefficient]) instead
        order = [tuple(pc[:2]) for pc in pairs]
        starts = {tuple(pc[:2]): pc[2] for pc in pairs if len(pc) > 2}
    if log:
        log("library scan: " + ", ".join(f"{p}:{c} {scores[(p, c)]:.3g}" for p, c in order))
    # 2. refit the best, each along (theta, its one coefficient): one compiled Jacobian
    fits = []
    for pl, nm in order:
        tp = time.perf_counter()
        i = placements.index(pl)
        col = int(offs[i]) + list(terms[i].columns).index(nm)
        Ef = np.zeros((k + 1, N))
        Ef[np.arange(k), np.arange(k)] = 1.0
        Ef[k, col] = 1.0
        c0 = coef[(pl, nm)]
        if (pl, nm) in starts:  # in physical units: the weight is coefficient / scale
            c0 = float(starts[(pl, nm)]) / float(terms[i].scale[list(terms[i].columns).index(nm)])
        ys = y0.at[col].set(c0)
        yf, rf, Jf, nsteps = _lm(ys, jnp.asarray(Ef), prob, steps, log, label=f"library {pl}:{nm}")
        f = evaluate_fit(
            prob,
            hprob,
            yf,
            rf,
            Jf,
            Ef,
            train,
            heldout,
            free,
            0.0,
            0.0,
            placement=pl,
            term_index=i,
            nsteps=nsteps,
            t0=tp,
            score=scores[(pl, nm)],
            kind="symbolic",
        )
        fits.append(f)
        if log:
            log(
                f"library {pl}:{nm}: {f.term.formula()}, rmse train {f.rmse_train:.3g} m, "
                f"held out {f.rmse_heldout:.3g} m"
            )
    if pairs is not None:
        return scores, fits
    best = {}
    for f, pc in zip(fits, order):
        fam = family(pc)
        if fam not in best or f.rmse_train < best[fam].rmse_train:
            best[fam] = f
    if log:
        log(f"library scan done in {time.perf_counter() - t0:.1f} s")
    return scores, list(best.values())


def scan_key(fit: NeuralFit) -> str:
    """The report's key of a library-scan refit: ``library:<placement>:<column>``."""
    cols = [c for c in fit.term.coefficients() if c != "1"] or ["1"]
    return f"library:{fit.placement}:{'+'.join(cols)}"
