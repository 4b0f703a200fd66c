"""Close the gap the library leaves: what :func:`idm_jax.diagnose.diagnose` calls when it
finds ``unmodelled: true``."""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from .._model import IDM
from .._params import IDMParams
from ..fit._problem import predict
from ..fit._stats import noise_floor
from ..io import Case
from ._describe import analyse, describe
from ._fit import JOINT_FREE, NeuralError, choose, fit_gap
from ._library import library_scan, scan_key
from ._symbolic import SYMBOLIC_R2, SYMBOLIC_RHO, SYMBOLIC_TOP, formula_variants, refit_symbolic
from ._term import PLACEMENTS


def split_heldout(recordings, heldout=None):
    """(train, heldout) stepping recordings: the named one, else a recording whose name
    contains ``heldout``, else the last stepping recording (with two or more)."""
    step = [r for r in recordings if r.experiment == "stepping"]
    if not step:
        raise NeuralError(
            "the case holds no stepping recording: the learned term of the "
            "stepping model needs one (fixed-body cases: "
            "idm_jax.neural.close_gap_rig)"
        )
    if heldout is not None:
        names = [heldout] if isinstance(heldout, str) else list(heldout)
        missing = [n for n in names if n not in {r.name for r in step}]
        if missing:
            raise NeuralError(
                f"held-out recording(s) {missing} are not stepping recordings "
                f"of the case ({[r.name for r in step]})"
            )
        held = [r for r in step if r.name in names]
    else:
        held = [r for r in step if "heldout" in r.name.lower()] or (
            step[-1:] if len(step) > 1 else []
        )
    held_names = {r.name for r in held}
    train = [r for r in step if r.name not in held_names]
    if not train:
        raise NeuralError("no recording left to train on: hold out fewer recordings")
    return train, held


def close_gap(
    case: Case,
    baseline=None,
    *,
    noise=None,
    heldout=None,
    placements=PLACEMENTS,
    top: int = 4,
    steps: int = 24,
    plot_path=None,
    symbolic: bool = True,
    library: bool = True,
    progress: bool = False,
    **kw,
) -> dict:
    """Fit a learned term where the library cannot explain the data, and describe it.

    **Arguments:**

    - `case`: the :class:`idm_jax.io.Case`.
    - `baseline`: the current model (:class:`IDM` or :class:`IDMParams`, e.g. the
      diagnosis' fit); default the package's defaults with the case's known parameters.
    - `noise`: the noise floor [m] (default: estimated from the baseline's residual).
    - `heldout`: the recording(s) to validate on (default: see :func:`split_heldout`).
    - `placements`, `top`, `steps`: candidates, how many are fitted, LM steps each.
    - `plot_path`: where to write the plot of the term against its main argument.
    - `symbolic`: also refit the sparse formula of the best :data:`SYMBOLIC_TOP` MLP
      fits (by held-out error) as a term of the vector field
      (:func:`idm_jax.neural.refit_symbolic`); the chosen model is the one that
      generalises best (``learned["model"]``: ``"mlp"`` or ``"symbolic"``).
    - `library`: also score every column of the symbolic library alone at every
      placement and refit the best :data:`LIBRARY_TOP` as one-column terms
      (:func:`idm_jax.neural.library_scan`): the physics-library start, which does not
      depend on what the MLPs found.

    **Returns:** the report's ``learned`` section (a dict; see docs/learned-term.md),
    with the baseline's and the learned model's errors on the training and the held-out
    recordings and the candidates compared.
    """
    t0 = time.perf_counter()
    if baseline is None:
        model = IDM(IDMParams(**case.parameters))
    elif isinstance(baseline, IDMParams):
        model = IDM(baseline)
    else:
        model = IDM(baseline.params, tuple(baseline.effects))
    train, held = split_heldout(case.recordings, heldout)
    free = tuple(f for f in JOINT_FREE if f not in case.parameters)
    if noise is None:
        pred = predict(model, train)
        noise = noise_floor([p - r.x for p, r in zip(pred, train)]) if pred else 3e-9
    g = fit_gap(
        model,
        train,
        held,
        placements=placements,
        free=free,
        noise=float(noise),
        top=top,
        steps=steps,
        progress=progress,
        **kw,
    )
    recs = train + held
    analyses, sym, lib_scores = {}, {}, {}

    def log(m):
        if progress:
            sys.stderr.write(f"[neural {time.perf_counter() - t0:6.1f} s] {m}\n")

    if library:
        refit = IDM(model.params.replace(**g.baseline_values), tuple(model.effects))
        lib_scores, lib_fits = library_scan(
            refit,
            train,
            held,
            free=free,
            noise=float(noise),
            placements=tuple(placements),
            log=log if progress else None,
        )
        for f in lib_fits:
            sym[scan_key(f)] = f
    if symbolic:
        tried = sorted(
            g.fits.values(),
            key=lambda f: (not math.isfinite(f.rmse_heldout), f.rmse_heldout, f.bic),
        )
        for f in tried[:SYMBOLIC_TOP]:
            a = analyses[f.placement] = analyse(f, recs)
            if a["r2"] < SYMBOLIC_R2:
                continue
            for j, terms in enumerate(formula_variants(a)):
                # the one-column variant only when the whole formula stops short of the
                # noise (read off the MLP fit's own residuals: `noise` may be an estimate
                # from the unrefitted model's)
                if j and s.rmse_train <= SYMBOLIC_RHO * noise_floor(  # noqa: F821  (s: j - 1)
                    [f.residuals[r.name] for r in train]
                ):
                    break
                s = refit_symbolic(
                    f,
                    a,
                    train,
                    held,
                    terms=terms,
                    prior=g.baseline_values,
                    noise=float(noise),
                    log=log if progress else None,
                )
                key = f.placement if j == 0 else f"{f.placement}:{'+'.join(terms)}"
                sym[key] = s
                log(
                    f"{key} symbolic: rmse train {s.rmse_train:.3g} m, held out "
                    f"{s.rmse_heldout:.3g} m, df {s.df:.1f}"
                )
    best = choose(list(g.fits.values()) + list(sym.values()), bool(held))
    learned = describe(
        best,
        recs,
        plot_path=plot_path,
        analysis=analyses.get(best.placement) if best.kind == "mlp" else None,
    )
    learned.update(
        {
            "noise_floor": float(noise),
            "baseline_rmse_train": g.baseline_rmse_train,
            "baseline_rmse_heldout": g.baseline_rmse_heldout,
            "train": [r.name for r in train],
            "heldout": [r.name for r in held],
            "scores": {p: float(s) for p, s in g.scores.items()},
            "candidates": {
                p: {
                    "rmse_train": f.rmse_train,
                    "rmse_heldout": f.rmse_heldout,
                    "bic": f.bic,
                    "df": f.df,
                }
                for p, f in g.fits.items()
            },
            "symbolic": {
                pl: {
                    "expression": f.term.formula(),
                    "terms": f.term.coefficients(),
                    "rmse_train": f.rmse_train,
                    "rmse_heldout": f.rmse_heldout,
                    "bic": f.bic,
                    "df": f.df,
                    "params": f.values,
                }
                for pl, f in sym.items()
            },
            "library_scores": {
                f"{p}:{c}": float(v)
                for (p, c), v in sorted(lib_scores.items(), key=lambda kv: -kv[1])[:8]
            },
            "params": best.values,
            "time_s": time.perf_counter() - t0,
        }
    )
    for k in ("rmse_heldout", "baseline_rmse_heldout"):
        if not math.isfinite(learned[k]):
            learned[k] = None
    learned["_fit"] = best  # not JSON: dropped by the report (see report_section)
    return learned


def report_section(learned: dict) -> dict:
    """The JSON-ready part of :func:`close_gap`'s result (drops private keys)."""
    out = {}
    for k, v in learned.items():
        if k.startswith("_"):
            continue
        out[k] = _json(v)
    return out


def _json(v):
    if isinstance(v, dict):
        return {str(k): _json(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json(x) for x in v]
    if isinstance(v, (np.floating, float)):
        v = float(v)
        return v if math.isfinite(v) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def close_gap_any(
    case: Case, baseline=None, *, noise=None, fit_fraction: float = 0.5, **kw
) -> dict:
    """:func:`close_gap` for a case with stepping recordings; for a fixed-body-only case,
    :func:`idm_jax.neural.close_gap_rig` on each record (fit on its ``fit_split``
    windows, else on the first `fit_fraction` of its duration and validate on the
    rest). Never raises for a case it
    cannot handle: returns ``{"error": message}`` instead (the diagnosis goes on)."""
    try:
        if any(r.experiment == "stepping" for r in case.recordings):
            return close_gap(case, baseline, noise=noise, **kw)
        from ._rig import close_gap_rig

        out = {"placement": "stroke", "records": {}}
        for rec in case.recordings:
            # the record's own fit_split if it has one (windows from its start here)
            t0, span = float(rec.t[0]), float(rec.t[-1] - rec.t[0])
            fw = (0.0, fit_fraction * span)
            if rec.fit_window is not None:
                fw = (rec.fit_window[0] - t0, rec.fit_window[1] - t0)
            extra = {}
            if rec.validate_window is not None:
                extra["validate_window"] = (
                    rec.validate_window[0] - t0,
                    rec.validate_window[1] - t0,
                )
            res = close_gap_rig(rec, fw, **extra)
            out["records"][rec.name] = res["learned"]
        first = next(iter(out["records"].values()))
        out.update(
            {
                k: first[k]
                for k in ("dependence", "inputs", "rmse_train", "rmse_heldout", "expression")
            }
        )
        return out
    except (NeuralError, ValueError) as exc:
        return {"error": str(exc)}


def verdict_line(learned: dict) -> str:
    """One sentence on what the learned term found (for the diagnosis' verdict)."""
    if "error" in learned:
        return f"No learned term: {learned['error']}"
    nm = lambda x: "n/a" if x is None else f"{x * 1e9:.3g} nm"  # noqa: E731
    v = learned.get("verdict") or f"a learned term depending on {learned.get('dependence')}"
    b = learned.get("baseline_rmse_heldout")
    return (
        f"Learned {v[0].lower() + v[1:]} Held-out RMS error {nm(b)} -> "
        f"{nm(learned.get('rmse_heldout'))} (noise floor {nm(learned.get('noise_floor'))})."
    )
