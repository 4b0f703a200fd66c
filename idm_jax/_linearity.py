r"""Whether the standard errors of an identification hold across its uncertainty.

A standard error is the curvature of the sum of squares *at the estimate*. Where the
model is strongly nonlinear in a parameter that the data pin only loosely, the
curvature changes within that parameter's own uncertainty, and a neighbour that looks
sharply pinned at the estimate is not: in the Stribeck curve
$g(v) = \mu_k + (\mu_s-\mu_k)\,e^{-(v/v_s)^2}$ a small `v_s` makes every slip run at
$\mu_k$ (pinned to 2 %), a `v_s` two standard errors larger spreads it over the curve
(the same `mu_k` pinned three times less well).

:func:`probe` checks it with the programs the joint fit already compiled: every
parameter that is not determined is moved by :data:`~idm_jax.fit._stats.PROBE_SIGMAS`
standard errors either way along its linear profile trace
(:func:`~idm_jax.fit._stats.trace_point`), the Jacobian is evaluated there, and a
determined parameter whose standard error grows by more than
:data:`~idm_jax.fit._stats.SE_GROWTH` at a probe is reported as not determined.
Cost: one Jacobian evaluation per probe (two per undetermined parameter).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import optimistix as optx

from ._identified import Stage
from ._stage import CHI2_TOL, _refit
from .fit import FitResult
from .fit._specs import as_idm, make_specs
from .fit._stats import (
    PROBE_CAP,
    PROBE_SIGMAS,
    SE_GROWTH,
    normal_inverse,
    se_growth,
    trace_point,
)


def probe(
    final: FitResult, params, recordings, drive: str, solver, progress: bool = False
) -> tuple[FitResult, list[str], Stage]:
    """`final` with the parameters whose standard error does not hold across an
    undetermined parameter's uncertainty dropped from `determined`; the warnings that
    say so; the probes' :class:`~idm_jax._identified.Stage`."""
    t0 = time.perf_counter()
    names = list(final.names)
    specs = make_specs(as_idm(final.model), names)
    dv = np.array([s.dvalue_dy(final.values[s.name]) for s in specs])
    y = np.array([float(s.to_y(final.values[s.name])) for s in specs])
    J0 = final.jacobian * dv[None, :]
    loose = [n for n in names if n not in final.determined]
    if not (loose and final.determined and np.all(np.isfinite(J0))):
        return final, [], _stage(loose, 0, recordings, final, drive, t0)
    cov_y = normal_inverse(J0)
    # a Gauss-Newton-family state holds the Jacobian of the point it started from after
    # one step (the compiled step of the joint fit); any other solver: zero steps
    steps = 1 if isinstance(solver, optx.AbstractGaussNewton) else 0
    growth: dict[str, tuple[float, str]] = {}
    n_probes = 0
    for u in loose:
        i = names.index(u)
        se_u = final.stderr[u] / abs(dv[i])
        if not (cov_y[i, i] > 0 and np.isfinite(se_u)):
            continue
        for sign in (1.0, -1.0):
            yp = trace_point(y, cov_y, i, sign * min(PROBE_SIGMAS * se_u, PROBE_CAP))
            point = {s.name: float(s.from_y(yp[j])) for j, s in enumerate(specs)}
            if not all(_admissible(s, point[s.name]) for s in specs):
                continue  # the trace leaves the parameters' domain: no statement
            res = _refit(
                params,
                [recordings],
                names,
                [point],
                drive,
                f"identify: probe {u} {'+' if sign > 0 else '-'}",
                solver,
                chi2_tol=CHI2_TOL,
                max_steps=steps,
                progress=progress,
            )[0]
            n_probes += 1
            # the Jacobian is the start point's, in physical units of the point the
            # step reached: back to the fitted variables with that point's scales
            dvr = np.array([s.dvalue_dy(res.values[s.name]) for s in specs])
            J1 = res.jacobian * dvr[None, :]
            if not np.all(np.isfinite(J1)):
                continue  # the model fails there: no statement
            for n, g in zip(names, se_growth(J0, J1)):
                if n in final.determined and g > growth.get(n, (0.0, ""))[0]:
                    growth[n] = (float(g), u)
    fragile = {n: gu for n, gu in growth.items() if gu[0] > SE_GROWTH}
    warnings = [
        f"{n}: its standard error grows {g:.1f}x when {u} moves by {PROBE_SIGMAS:g} of its "
        f"standard errors (the data pin {n} only given {u}): not determined; fix {u} "
        f"or add recordings that pin it"
        for n, (g, u) in fragile.items()
    ]
    kept = [n for n in final.determined if n not in fragile]
    out = dataclasses.replace(final, determined=kept)
    return out, warnings, _stage(loose, n_probes, recordings, final, drive, t0)


def _admissible(spec, value: float) -> bool:
    """A finite value, positive for a constant fitted in log space."""
    return bool(np.isfinite(value) and (spec.transform != "log" or value > 0))


def _stage(loose, n, recordings, final, drive, t0) -> Stage:
    return Stage(
        name="linearity",
        free=tuple(loose),
        recordings=tuple(r.name for r in recordings),
        starts=n,
        refined=0,
        best_rmse=final.rmse_total,
        time_s=time.perf_counter() - t0,
        drive=drive,
    )
