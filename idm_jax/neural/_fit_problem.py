r"""The regularised least-squares problem of a learned term's fit (:mod:`._fit`).

The variable is the free physical parameters (transformed: log-relative, or relative to
``max(|v0|, 0.05)`` for the signed Bouc-Wen ones) followed by the learned terms' weights;
the residuals are every recording's samples, then the L2 rows on the weights and the
prior rows on the physical parameters. Here: the problem, its residuals and Jacobian
along a direction matrix (compiled once per shape), the Levenberg-Marquardt run along
it, the problem's construction from recordings, and the split of its residual vector
back into recordings.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from .._fold import with_folds
from .._model import IDM
from .._simulate import SolverConfig, _simulate_jit, step_budget
from ..fit import FIT_SOLVER, RESIDUAL_SCALE
from ..fit._problem import AbstractProblem
from ..fit._progress import Progress
from ..fit._solve import solve_along

SIGNED = ("alpha", "beta", "gamma")
FAILED = 1e-3


class _Problem(AbstractProblem):
    model: IDM  # physical parameters at their start, then the base effects, then terms
    waveforms: tuple
    ts: tuple
    xs: tuple
    lam_w: jax.Array  # L2 weight on the MLP weights [um^2 per weight^2]
    lam_p: jax.Array  # prior weight on the physical parameters
    y_prior: jax.Array  # prior centre (transformed physical parameters)
    stretch: jax.Array  # (N,) ones: the variable is unscaled (see solve_along)
    free: tuple = eqx.field(static=True)
    v0: tuple = eqx.field(static=True)
    n_terms: int = eqx.field(static=True)
    cycles: tuple = eqx.field(static=True)
    max_steps: tuple = eqx.field(static=True)
    config: SolverConfig = eqx.field(static=True, default=FIT_SOLVER)

    def to_model(self, y) -> IDM:
        k = len(self.free)
        m = self.model
        if k:
            vals = [
                v0 + max(abs(v0), 0.05) * y[i] if f in SIGNED else v0 * jnp.exp(y[i])
                for i, (f, v0) in enumerate(zip(self.free, self.v0))
            ]
            m = eqx.tree_at(
                lambda mm: tuple(getattr(mm.params, f) for f in self.free),
                m,
                tuple(jnp.asarray(v, dtype=float) for v in vals),
            )
        i0 = len(m.effects) - self.n_terms
        _, unravel = ravel_pytree([e.weights for e in m.effects[i0:]])
        ws = unravel(y[k:])
        return eqx.tree_at(lambda mm: [e.weights for e in mm.effects[i0:]], m, ws)

    def predict(self, y):
        m = self.to_model(y)
        return tuple(
            _simulate_jit(m, w, c, ts, self.config, ms).x
            for w, c, ts, ms in zip(self.waveforms, self.cycles, self.ts, self.max_steps)
        )

    @property
    def n_data(self) -> int:
        """Samples of every recording, then one penalty row per variable."""
        return int(sum(x.shape[-1] for x in self.xs) + self.stretch.shape[-1])

    def residuals(self, y):
        out = [
            jnp.where(jnp.isfinite(p), p - x, FAILED) / RESIDUAL_SCALE
            for p, x in zip(self.predict(y), self.xs)
        ]
        k = len(self.free)
        out.append(jnp.sqrt(self.lam_w) * y[k:])
        out.append(jnp.sqrt(self.lam_p) * (y[:k] - self.y_prior))
        return jnp.concatenate(out)


@eqx.filter_jit
def _residuals(y, problem):
    return problem.residuals(y)


@eqx.filter_jit
def _jacobian(y, E, problem):
    """Columns of the Jacobian along the rows of E (one jvp each, vmapped)."""
    f = problem.residuals
    return jax.vmap(lambda e: jax.jvp(f, (y,), (e,))[1])(E).T


def _lm(y, E, problem, max_steps, log=None, rtol=1e-4, label=""):
    """Levenberg-Marquardt (the fitting layer's, optimistix's) along the rows of E,
    from y. Returns (y, r, J along the rows of E, steps)."""
    with Progress(label or "learned term", max_steps, enabled=log is not None) as bar:
        y, r, J, steps = solve_along(problem, y, E, max_steps=max_steps, rtol=rtol, progress=bar)
    if log:
        log(f"{label} Levenberg-Marquardt: {steps} steps, cost {float(np.sum(r**2)):.5g}")
    return y, r, J, steps


def _problem(model, recs, free, n_terms, lam_w, lam_p=0.0, y_prior=None):
    ws, ts, xs, cyc, ms = [], [], [], [], []
    for r in recs:
        w, c = r.waveform(), r.cycles()
        ws.append(w)
        ts.append(jnp.asarray(r.t - r.t[0], dtype=float))
        xs.append(jnp.asarray(r.x, dtype=float))
        cyc.append(int(c))
        ms.append(step_budget(w, int(c), FIT_SOLVER))
    v0 = tuple(float(getattr(model.params, f)) for f in free)
    yp = jnp.zeros(len(free)) if y_prior is None else jnp.asarray(y_prior)
    i0 = len(model.effects) - n_terms
    n_w = int(ravel_pytree([e.weights for e in model.effects[i0:]])[0].size)
    return _Problem(
        model=model,
        waveforms=tuple(ws),
        ts=tuple(ts),
        xs=tuple(xs),
        lam_w=jnp.asarray(float(lam_w)),
        lam_p=jnp.asarray(float(lam_p)),
        y_prior=yp,
        stretch=jnp.ones(len(free) + n_w),
        free=tuple(free),
        v0=v0,
        n_terms=n_terms,
        cycles=tuple(cyc),
        max_steps=tuple(ms),
        # exact exponents (the drives' p, n unless fitted): compiled in
        config=with_folds(FIT_SOLVER, model, ws, exclude=tuple(free)),
    )


def _split(res_vec, recs):
    """recording name -> its residuals [m] from the stacked residual vector."""
    out, i = {}, 0
    for rec in recs:
        out[rec.name] = np.asarray(res_vec[i : i + len(rec)]) * RESIDUAL_SCALE
        i += len(rec)
    return out


def _heldout_residuals(hprob, y, heldout):
    if hprob is None:
        return {}
    return _split(np.asarray(_residuals(jnp.asarray(y), hprob)), heldout)
