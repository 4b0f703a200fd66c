r"""The learned term made physics: its sparse symbolic formula, refitted as a term.

The MLP of :mod:`idm_jax.neural._term` closes the gap, but it trades freely with the
paper's parameters (a quadratic drag on the main body against a narrower Bouc-Wen
loop and a smaller $d_{33}$: both fit two training amplitudes, only one generalises).
Its sparse symbolic fit (STLSQ over the library below, :func:`idm_jax.neural.stlsq`)
names the mechanism with a handful of coefficients; refitted *as a term of the vector
field*, jointly with the physical parameters,

$$f(u) = \sum_j c_j\,\phi_j(u) ,$$

it has a few degrees of freedom instead of dozens, and the recordings pin them down.
:func:`refit_symbolic` does that refit; :func:`idm_jax.neural.close_gap` keeps it
when it generalises better to the held-out recording (or as well, with fewer
parameters).

The library $\phi_j$ per input (:func:`library_columns`): a constant; for a velocity
$v$: $v$, $v\lvert v\rvert$, $\mathrm{sign}\,v$ (as $\tanh(v / 0.05\sigma_v)$), $\lvert v\rvert$;
a position $x$: $x$ and $t\,(x - \bar x)$; the PE's compression $\delta$: $\delta$ and
$\mathrm{sign}\,\delta$ ($\tanh(\delta/0.1\sigma_\delta)$, and at the other widths
:data:`SAT_WIDTHS` as ``sign(delta)@w``); $V$, $\dot V$ (bounded),
$h$; slow time $t - \bar t$, $(t - \bar t)V$; and $\sin$, $\cos(2\pi f t)$ at a detected
frequency $f$ that is not a drive harmonic.
"""

from __future__ import annotations

import math
import time

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from .._model import IDM
from ..fit import RESIDUAL_SCALE
from ._fit import SIGNED, NeuralFit, _lm, _problem, evaluate_fit
from ._term import OUT_SCALE, OUT_UNITS, TERM_CLASSES

#: the symbolic refit is tried on candidates whose STLSQ fit explains this share of the
#: learned term's variance (below it, the formula is not a description of the term)
SYMBOLIC_R2 = 0.5
#: how many MLP fits (the best by held-out error) get a symbolic refit (4: every one
#: close_gap fits by default)
SYMBOLIC_TOP = 4
#: the one-column variant (:func:`formula_variants`) is refitted only when the whole
#: formula's refit stays above this multiple of the noise on the training recordings
SYMBOLIC_RHO = 1.2


#: widths (x the compression's spread) of the saturation columns
#: ``sign(delta)@w`` = tanh(delta / (w s_delta)) beside ``sign(delta)`` (w = 0.1): a play
#: or a dead zone of unknown width (the backlash's b is a few nm, ~1 % of s_delta).
#: Scanned alone by :func:`idm_jax.neural.library_scan`; not in the STLSQ description
#: (five nearly collinear columns)
SAT_WIDTHS = (0.003, 0.01, 0.03, 0.3)


def library_columns(names, u, center, spread, f_extra=None, xp=np) -> dict:
    """The symbolic library for a term with inputs `names`: name -> column values.

    `u` holds the raw inputs (one row per input: arrays along trajectories, or scalars
    at one instant with ``xp=jnp``); `center`, `spread` each input's mean and spread;
    `f_extra` [Hz] a non-harmonic frequency for the sin/cos pair (``None``: no pair).
    """
    names = tuple(names)
    u = {n: u[i] for i, n in enumerate(names)}
    c = {n: center[i] for i, n in enumerate(names)}
    sp = {n: spread[i] for i, n in enumerate(names)}
    tc = u["t"] - c["t"]
    cols = {"1": xp.ones_like(tc)}
    vel = "v1" if "v1" in u else "v" if "v" in u else None
    if vel:
        v = u[vel]
        sv = xp.maximum(sp[vel], 1e-12)
        cols.update(
            {"v": v, "v|v|": v * xp.abs(v), "sign(v)": xp.tanh(v / (0.05 * sv)), "|v|": xp.abs(v)}
        )
    for n in ("x1", "x"):
        if n in u:
            cols[n] = u[n]
            cols[f"t*{n}"] = tc * (u[n] - c[n])
    if "delta" in u:
        sd = xp.maximum(sp["delta"], 1e-15)
        cols.update({"delta": u["delta"], "sign(delta)": xp.tanh(u["delta"] / (0.1 * sd))})
        for w in SAT_WIDTHS:
            cols[f"sign(delta)@{w:g}"] = xp.tanh(u["delta"] / (w * sd))
    if "V" in u:
        cols["V"] = u["V"]
    if "dVdt" in u:
        cols["dV/dt"] = u["dVdt"]
    if "h" in u:
        cols["h"] = u["h"]
    cols["t"] = tc
    if "V" in u:
        cols["t*V"] = tc * u["V"]
    if f_extra is not None:
        cols["sin"] = xp.sin(2 * np.pi * f_extra * u["t"])
        cols["cos"] = xp.cos(2 * np.pi * f_extra * u["t"])
    return cols


def _fmt(x):
    return f"{x:.3g}"


def expression(coefs, out_unit) -> str:
    parts = [f"{_fmt(c)}" + ("" if n == "1" else f"*{n}") for n, c in coefs.items()]
    return (" + ".join(parts) if parts else "0").replace("+ -", "- ") + f"  [{out_unit}]"


def _mixin(cls):
    """A symbolic term acting where `cls` (a neural placement class) acts."""

    class Symbolic(cls):
        r"""A symbolic term $f(u) = \sum_j w_j s_j \phi_j(u)$ at this placement.

        The fields of the neural term are reused: `weights` holds the coefficients
        $w_j$ (O(1); fitted), `structure` the column names (static), `center`/`spread`
        the inputs' means and spreads, plus `scale` $s_j$ (output units per column
        unit) and `freq` [Hz] of the sin/cos pair (0 without one)."""

        scale: jnp.ndarray
        freq: jnp.ndarray

        def value(self, u_raw):
            cols = library_columns(
                self.input_names,
                u_raw,
                self.center,
                self.spread,
                self.freq if "sin" in self.structure else None,
                jnp,
            )
            phi = jnp.stack([cols[n] for n in self.structure])
            return jnp.dot(self.weights * self.scale, phi)

        @property
        def columns(self) -> tuple[str, ...]:
            return tuple(self.structure)

        def formula(self) -> str:
            """The term as a formula in physical units, e.g. ``-1.3e+04*v|v|  [N]``."""
            return expression(self.coefficients(), OUT_UNITS[self.placement])

        def coefficients(self) -> dict[str, float]:
            """name -> coefficient in physical units (output per column unit)."""
            c = np.asarray(self.weights) * np.asarray(self.scale)
            return {n: float(v) for n, v in zip(self.structure, c) if v != 0.0}

    Symbolic.__name__ = Symbolic.__qualname__ = "Symbolic" + cls.__name__[len("Neural") :]
    return Symbolic


SYMBOLIC_CLASSES = {pl: _mixin(cls) for pl, cls in TERM_CLASSES.items()}


def make_symbolic_term(placement, coefs, center, spread, col_std, f_extra=None):
    """A symbolic term at `placement` with the library's columns, the active ones
    (`coefs`: name -> coefficient in physical units) at their values, the rest zero.

    `col_std` (name -> spread of the column along the data) sets each column's scale so
    that its weight is O(1) at the placement's output scale."""
    cls = SYMBOLIC_CLASSES[placement]
    names = tuple(
        library_columns(
            cls.input_names,
            np.zeros((len(cls.input_names), 1)),
            np.zeros(len(cls.input_names)),
            np.ones(len(cls.input_names)),
            f_extra,
        )
    )
    unknown = [n for n in coefs if n not in names]
    if unknown:
        raise ValueError(f"{placement}: unknown library column(s) {unknown} (use {names})")
    out = OUT_SCALE[placement]
    scale = np.array(
        [out / max(float(col_std.get(n, 1.0)), 1e-300) if n != "1" else out for n in names]
    )
    w = np.array([coefs.get(n, 0.0) for n in names]) / scale
    return cls(
        weights=jnp.asarray(w, dtype=float),
        structure=names,
        center=jnp.asarray(center, dtype=float),
        spread=jnp.asarray(spread, dtype=float),
        out_scale=1.0,
        scale=jnp.asarray(scale, dtype=float),
        freq=jnp.asarray(0.0 if f_extra is None else float(f_extra)),
    )


def formula_variants(analysis: dict) -> list[dict[str, float]]:
    """The formulas refitted for one learned term (name -> starting coefficient):
    STLSQ's whole formula and, when it has more than one non-constant column, the best
    one-column formula (the column whose least-squares fit alone explains most of the
    term's variance, at that fit's coefficient). The MLP's formula carries what the MLP
    traded with the physical parameters (a constant and a ``sign v`` against the
    friction law, a ``v`` beside the ``v|v|``); the one-column refit starts clean.
    A formula with nothing but a constant gives no variant."""
    terms = analysis["terms"]
    live = [n for n in terms if n != "1"]
    if not live:
        return []
    out = [dict(terms)]
    if len(live) > 1:
        f = np.asarray(analysis["f"]) - np.mean(analysis["f"])
        best, r2, coef = None, -1.0, 0.0
        for n, col in analysis["cols"].items():
            if n == "1":
                continue
            c = np.asarray(col) - np.mean(col)
            cc = float(c @ c)
            if cc <= 0:
                continue
            k = float(c @ f) / cc
            r = k * k * cc / max(float(f @ f), 1e-300)
            if r > r2:
                best, r2, coef = n, r, k
        if best is not None and (best,) != tuple(live):
            out.append({best: coef})
    return out


def refit_symbolic(
    fit: NeuralFit,
    analysis: dict,
    train,
    heldout,
    *,
    prior: dict,
    noise: float,
    terms: dict | None = None,
    start: dict | None = None,
    prior_rel: float = math.inf,
    steps: int = 30,
    log=None,
) -> NeuralFit | None:
    """Refit the symbolic formula of `fit`'s learned term as a term of the vector field,
    jointly with the physical parameters `fit.values` (from there). No prior by default
    (`prior_rel` = inf): the MLP needed one to keep it from trading a Coulomb level
    for a learned ``sign v``, but a formula of a few columns is pinned down by the data,
    and a prior centred on the baseline refit (`prior`: where the friction law had
    absorbed what is missing, e.g. ``mu_s < mu_k`` imitating a drag) holds the refit
    half-way (drag, seed 1: 1.2x the noise on the training recordings, 1.7x held out
    with the prior; see docs/learned-term.md).

    `analysis`: :func:`idm_jax.neural.analyse` of `fit` (its formula, the inputs'
    centres and spreads, each column's spread, the frequency of a sin/cos pair).
    `terms`: the columns refitted and their starting coefficients (default: the whole
    formula; see :func:`formula_variants`); `start`: physical values to start from instead of
    `fit.values`. Returns a :class:`NeuralFit` with ``kind="symbolic"``,
    or ``None`` when the formula has nothing but a constant.
    """
    t0 = time.perf_counter()
    coefs = dict(analysis["terms"] if terms is None else terms)
    if not any(n != "1" for n in coefs):
        return None
    term = make_symbolic_term(
        fit.placement,
        coefs,
        analysis["center"],
        fit.term.spread,
        analysis["col_std"],
        analysis["f_extra"],
    )
    params = fit.model.params
    if start:
        params = eqx.tree_at(
            lambda p: tuple(getattr(p, f) for f in start),
            params,
            tuple(jnp.asarray(float(v)) for v in start.values()),
        )
    base = IDM(params, tuple(fit.model.effects[:-1]) + (term,))
    free = tuple(fit.values)
    k = len(free)
    v0 = [float(getattr(base.params, f)) for f in free]
    y_prior = np.array(
        [
            (prior[f] - v) / max(abs(v), 0.05) if f in SIGNED else math.log(prior[f] / v)
            for f, v in zip(free, v0)
        ]
    )
    n = sum(len(r) for r in train)
    s2 = (noise / RESIDUAL_SCALE) ** 2
    lam_p = n * s2 / prior_rel**2 if math.isfinite(prior_rel) else 0.0
    prob = _problem(base, train, free, 1, 0.0, lam_p, y_prior)
    hprob = _problem(base, heldout, free, 1, 0.0) if heldout else None
    w0 = ravel_pytree(term.weights)[0]
    y0 = jnp.concatenate([jnp.zeros(k), w0])
    N = int(y0.size)
    active = [i for i in range(k)] + [k + j for j, nm in enumerate(term.columns) if nm in coefs]
    E = np.zeros((N, N))  # padded to one shape per placement (one compile)
    for r, i in enumerate(active):
        E[r, i] = 1.0
    E = jnp.asarray(E)
    yf, rf, Jf, nsteps = _lm(y0, E, prob, steps, log, label=f"{fit.placement} symbolic")
    return evaluate_fit(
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
        0.0,
        placement=fit.placement,
        term_index=None,
        nsteps=nsteps,
        t0=t0,
        score=fit.score,
        kind="symbolic",
    )
