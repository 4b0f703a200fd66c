r"""Structural constants folded into the compiled solve.

Two exponents of the model are almost always one of a few exact values, and the
general formula costs far more than the special one in every stage of every step:

- the superellipse's $p$: the ellipse ($p = 2$) and the triangle ($p = 1$). The general
  fall (:func:`idm_jax.waveforms._fall_with_rates`) evaluates 8 transcendental functions;
  the ellipse's closed form one square root, the triangle's none;
- the Leuven exponent $n$: $n = 1$ (LuGre) makes $|F_h/g|^n$ an ``abs`` instead of a
  log and an exp.

When such a value is *concrete* at the call (not traced: nobody differentiates with
respect to it there), the entry point records it in ``SolverConfig.fold`` (static), and
the solve replaces the leaf by the Python float inside its trace, so XLA compiles the
special form (:func:`with_folds` at the boundary, :func:`fold_args` in the vector field).
Measured on the IDM (forward ellipse, 100 cycles, one lane): 1.7-1.8x less time per step
(benchmarks/RESULTS.md, "Exact exponents compiled into the solve"). The folded program
is a separate compile: the ellipse, the triangle and every other p are three programs;
all other values share one.

Safety: :func:`guard` multiplies the solution by NaN wherever a folded leaf's actual
value differs from the folded one (a config reused with other values), so a mismatch
ends in the entry points' non-finite-state error, never in a silently wrong answer.
"""

from __future__ import annotations

import dataclasses
import os

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ._params import IDMParams

# IDM_JAX_FOLD=0 (or idm_jax._fold.ENABLED = False at run time) compiles the general
# formulas everywhere: for benchmarks of the gain, and to rule the fold out when debugging
ENABLED = os.environ.get("IDM_JAX_FOLD", "1") != "0"

# name -> the values that have a special form
FOLDABLE = {
    "n": (1.0,),
    "p": (1.0, 2.0),
}


def _concrete(x):
    """x as a numpy array when it is a concrete value, else None (a tracer)."""
    try:
        return np.asarray(x, dtype=float)
    except Exception:  # a tracer: its value is not known here
        return None


def _single(values, allowed):
    """The one value every entry of `values` takes, if it is in `allowed`; else None."""
    if any(v is None or v.size == 0 for v in values):
        return None
    flat = np.unique(np.concatenate([v.ravel() for v in values]))
    if flat.size == 1 and float(flat[0]) in allowed:
        return float(flat[0])
    return None


def folds_for(model, waveforms, exclude=()) -> tuple[tuple[str, float], ...]:
    """The folds that hold for `model` and every waveform in `waveforms` (one waveform,
    or a sequence; leaves may carry a batch axis: every lane must agree). Names in
    `exclude` (a fit's free parameters) are never folded."""
    from .waveforms import Superellipse

    if not ENABLED:
        return ()
    out = []
    params = getattr(model, "params", None)
    if "n" not in exclude and isinstance(params, IDMParams):
        v = _single([_concrete(params.n)], FOLDABLE["n"])
        if v is not None:
            out.append(("n", v))
    ws = tuple(waveforms) if isinstance(waveforms, (list, tuple)) else (waveforms,)
    if "p" not in exclude and ws and all(isinstance(w, Superellipse) for w in ws):
        v = _single([_concrete(w.p) for w in ws], FOLDABLE["p"])
        if v is not None:
            out.append(("p", v))
    return tuple(out)


def with_folds(config, model, waveforms, exclude=()):
    """`config` with ``fold`` set to :func:`folds_for` (the same object if unchanged)."""
    fold = folds_for(model, waveforms, exclude)
    if fold == getattr(config, "fold", ()):
        return config
    return dataclasses.replace(config, fold=fold)


def common_folds(configs):
    """The folds every config in `configs` shares (for one program serving them all)."""
    first = configs[0].fold
    return tuple(f for f in first if all(f in c.fold for c in configs[1:]))


def fold_args(fold, model, waveform):
    """Inside the trace: the folded leaves replaced by their Python floats."""
    for name, value in fold:
        if name == "n":
            model = eqx.tree_at(lambda m: m.params.n, model, value)
        elif name == "p":
            waveform = eqx.tree_at(lambda w: w.p, waveform, value)
    return model, waveform


def guard(fold, model, waveform):
    """1.0, or NaN where a folded leaf's actual value is not the folded one."""
    g = jnp.asarray(1.0)
    for name, value in fold:
        leaf = model.params.n if name == "n" else waveform.p
        g = g * jnp.where(jnp.asarray(leaf) == value, 1.0, jnp.nan)
    return g
