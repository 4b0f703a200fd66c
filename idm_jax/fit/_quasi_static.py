"""The quasi-static Bouc-Wen model of a PE far below its resonance, and its fit."""

from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from ._fit import FitResult
from ._problem import RESIDUAL_SCALE
from ._specs import FitError, new_spec
from ._stats import uncertainty


@functools.partial(jax.jit, static_argnames=("substeps",))
def quasi_static_bouc_wen(V, d33, alpha, beta, gamma, x0=0.0, h0=0.0, substeps: int = 4):
    r"""The PE's displacement $x = d_{33} V - h + x_0$ with eq. (3) integrated along V.

    Far below the PE's resonance (a 1 Hz drive against a kHz mode) eq. (6) reduces to
    $k_p x_p = F_p - k_p h$, i.e. $x_p = d_{33}V - h$. Because eq. (3) is rate
    independent, h follows from the voltage path alone: between samples V is linear,
    and $dh/ds = \alpha d_{33}\Delta V - \beta|\Delta V| h - \gamma \Delta V |h|$ is
    integrated over $s \in [0, 1]$ with `substeps` RK4 steps (a `lax.scan`).

    **Returns:** ``(x, h)`` at the samples [m].
    """
    V = jnp.asarray(V, dtype=float)
    dV = jnp.diff(V)

    def rate(h, d):
        return alpha * d33 * d - beta * jnp.abs(d) * h - gamma * d * jnp.abs(h)

    def step(h, d):
        ds = 1.0 / substeps

        def sub(h, _):
            k1 = rate(h, d)
            k2 = rate(h + 0.5 * ds * k1, d)
            k3 = rate(h + 0.5 * ds * k2, d)
            k4 = rate(h + ds * k3, d)
            return h + ds / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4), None

        h, _ = jax.lax.scan(sub, h, None, length=substeps)
        return h, h

    _, hs = jax.lax.scan(step, jnp.asarray(h0, dtype=float), dV)
    h = jnp.concatenate([jnp.asarray(h0, dtype=float)[None], hs])
    return d33 * V - h + x0, h


#: Quasi-static parameters: name -> (transform, typical scale).
QS_PARAMS = {
    "d33": ("log", 1e-7),
    "alpha": ("linear", 0.1),
    "beta": ("linear", 1e-3),
    "gamma": ("linear", 1e-3),
    "x0": ("linear", 1e-6),
}


def _qs_residual(y, args):
    V, x, mask, fixed, names, scales = args
    vals = dict(fixed)
    for i, n in enumerate(names):
        vals[n] = scales[i] * (jnp.exp(y[i]) if QS_PARAMS[n][0] == "log" else y[i])
    pred, _ = quasi_static_bouc_wen(
        V, vals["d33"], vals["alpha"], vals["beta"], vals["gamma"], vals["x0"]
    )
    return jnp.where(mask, pred - x, 0.0) / RESIDUAL_SCALE


@functools.partial(jax.jit, static_argnames=("names", "max_steps"))
def _qs_run(y0, V, x, mask, fixed, names, scales, max_steps, rtol):
    solver = optx.LevenbergMarquardt(rtol=rtol, atol=rtol)
    args = (V, x, mask, fixed, names, scales)
    sol = optx.least_squares(_qs_residual, solver, y0, args, max_steps=max_steps, throw=False)
    r = _qs_residual(sol.value, args)
    J = jax.jacfwd(_qs_residual)(sol.value, args)
    return sol.value, sol.stats["num_steps"], sol.result._value, r, J


def fit_quasi_static(
    V,
    x,
    start: dict,
    free=("d33", "alpha", "beta", "gamma", "x0"),
    *,
    mask=None,
    max_steps: int = 100,
    rtol: float = 1e-10,
) -> FitResult:
    """Fit the quasi-static Bouc-Wen model (:func:`quasi_static_bouc_wen`) to `x` [m].

    `start` gives every parameter of ``QS_PARAMS`` (d33, alpha, beta, gamma, x0); those
    not in `free` stay fixed. `mask` (bool array) selects the samples that enter the
    fit (the model always runs over the whole record, so the state h is continuous):
    fit on one part, validate on the rest. Standard errors as in :func:`fit`.
    """
    V = jnp.asarray(V, dtype=float)
    x = jnp.asarray(x, dtype=float)
    mask = jnp.ones(x.shape, bool) if mask is None else jnp.asarray(mask, bool)
    free = tuple(free)
    missing = set(QS_PARAMS) - set(start)
    if missing:
        raise FitError(f"start needs values for {sorted(missing)}")
    unknown = set(free) - set(QS_PARAMS)
    if unknown:
        raise FitError(
            f"unknown quasi-static parameter(s) {sorted(unknown)}; use {list(QS_PARAMS)}"
        )
    specs = []
    for n in free:
        tr, typ = QS_PARAMS[n]
        specs.append(
            new_spec(
                n, -1, n, tr, typ if tr == "log" else (abs(float(start[n])) or typ), float(start[n])
            )
        )
    scales = jnp.asarray([s.scale for s in specs])
    y0 = jnp.asarray([s.to_y(float(start[s.name])) for s in specs])
    fixed = {k: jnp.asarray(float(v)) for k, v in start.items() if k not in free}
    t0 = time.perf_counter()
    y, n_iter, code, r, J = _qs_run(
        y0, V, x, mask, fixed, free, scales, int(max_steps), float(rtol)
    )
    t_el = time.perf_counter() - t0
    y = np.asarray(y)
    m = np.asarray(mask)
    r = np.asarray(r)[m] * RESIDUAL_SCALE
    J = np.asarray(J)[m] * RESIDUAL_SCALE
    values = {s.name: float(s.from_y(y[i])) for i, s in enumerate(specs)}
    dv = np.array([s.dvalue_dy(values[s.name]) for s in specs])
    J_phys = J / dv[None, :]
    stderr, corr, cov, warn = uncertainty(J_phys, r, values, specs, free)
    allv = {**{k: float(v) for k, v in start.items()}, **values}
    pred = np.asarray(
        quasi_static_bouc_wen(
            V, allv["d33"], allv["alpha"], allv["beta"], allv["gamma"], allv["x0"]
        )[0]
    )
    if int(code) != 0:
        warn.insert(0, f"Levenberg-Marquardt did not converge in {int(n_iter)} steps")
    return FitResult(
        model=allv,
        values=values,
        stderr=stderr,
        corr=corr,
        names=free,
        rmse={"fit": float(np.sqrt(np.mean(r**2)))},
        rmse_total=float(np.sqrt(np.mean(r**2))),
        residuals={"fit": r},
        predictions={"all": pred},
        jacobian=J_phys,
        cost=float(np.sum(r**2)),
        n_data=int(r.size),
        n_iter=int(n_iter),
        success=int(code) == 0,
        warnings=warn,
        cov=cov,
        time_s=t_el,
        start={k: float(start[k]) for k in free},
    )
