r"""Batch least squares: fit model parameters to recordings with optimistix.

The residual of a recording is the model's prediction minus the measurement, sample by
sample: the sensor reading `traj.x` of a simulated stepping run against `rec.x`, or the
PE end `x_p` of the fixed-body rig (eq. 6) against `rec.x`. Each recording is simulated
with its own drive (`rec.waveform()`, `rec.cycles()` periods) at its sample times
`rec.t - rec.t[0]`. Several recordings (of either experiment) are fitted jointly by
stacking their residuals.

**Parameters in a transformed space.** Positive constants (`sigma0`, `mu_s`, `v_s`,
`d33`, ...) are fitted as $\log(\theta/\theta_{ref})$, so they stay physical; the
Bouc-Wen `alpha`, `beta`, `gamma` may be signed and are fitted linearly, divided by a
scale (their start magnitude). Effect parameters (``"EFFECTNAME.FIELD"``) use the
effect class's ``param_info`` (field -> (``"log"|"linear"``, typical scale)) when it
has one, else log for a positive start and linear otherwise.

**Solver.** `optimistix.LevenbergMarquardt` on residuals scaled to micrometres. LM
linearises the residual in forward mode; the residual wraps the ODE solve in a
`jax.custom_jvp` whose rule builds the whole Jacobian with one `jax.jacfwd`
(`diffrax.ForwardMode` inside), so each LM step costs one forward sensitivity solve
(k tangents) instead of a linearisation that is re-run for every column. The whole
fit, the Jacobian at the optimum included, is one `eqx.filter_jit` call, compiled once
per problem *structure* (names, experiments, sample counts): a second fit of the same
shape reuses it, and :func:`fit_batch` vmaps it over many data sets at once.

**Uncertainty.** At the optimum $\hat\theta$, with the Jacobian $J$ in physical units,
$\hat\sigma^2 = SSR/(n-k)$ and $\mathrm{Cov} = \hat\sigma^2 (J^T J)^{-1}$ (computed by
an SVD of the column-scaled Jacobian). When $J^TJ$ is near-singular the result says,
in `warnings`, which parameters the data cannot separate (the largest components of
the smallest singular vectors, and pairs with |correlation| > 0.99), instead of
reporting huge standard errors without comment.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
import time
from typing import Any, Sequence

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from ._fold import common_folds, with_folds
from ._model import IDM, FixedBody
from ._params import PARAMETER_TABLE, IDMParams
from ._simulate import (
    SolverConfig,
    _simulate_fixed_jit,
    _simulate_jit,
    step_budget,
)
from ._sharding import sharded_vmap
from .io import EXPERIMENTS, Recording

#: Residuals are divided by this [m] inside the solver (they are O(1) in micrometres).
RESIDUAL_SCALE = 1e-6
#: Residual [m] that replaces a prediction the ODE solver could not produce (a failed
#: solve makes the step look very bad, so LM rejects it and shrinks its trust region).
FAILED_PREDICTION = 1e-3
#: Bouc-Wen parameters may be signed: fitted linearly (all other symbols in log space).
SIGNED_SYMBOLS = ("alpha", "beta", "gamma")
#: |correlation| above which two parameters are reported as not separable.
CORR_WARN = 0.99
#: Condition number of the column-scaled Jacobian above which J^T J counts as
#: near-singular (its square, ~1e10, is where Gauss-Newton loses ~10 digits).
COND_WARN = 1e5

#: The solver configuration used inside fits: the simulator's defaults with the forward-
#: mode adjoint that LM's forward Jacobian needs.
FIT_SOLVER = SolverConfig(adjoint=diffrax.ForwardMode())


class FitError(ValueError):
    """A fit was set up wrongly (unknown name, empty data, bad start) or failed."""


# ---------------------------------------------------------------------------------------
# Parameter specification: where each free name lives and how it is transformed.


@dataclasses.dataclass(frozen=True)
class _Spec:
    name: str
    effect: int  # -1: an IDMParams symbol, else the index into model.effects
    field: str
    transform: str  # "log" | "linear"
    scale: float

    def get(self, model: IDM):
        if self.effect < 0:
            return getattr(model.params, self.field)
        return getattr(model.effects[self.effect], self.field)

    def to_y(self, value):
        if self.transform == "log":
            return jnp.log(value / self.scale)
        return value / self.scale

    def from_y(self, y):
        if self.transform == "log":
            return self.scale * jnp.exp(y)
        return self.scale * y

    def dvalue_dy(self, value):
        return value if self.transform == "log" else self.scale


def _as_idm(model) -> IDM:
    if isinstance(model, IDM):
        return model
    if isinstance(model, FixedBody):
        return IDM(model.params)
    if isinstance(model, IDMParams):
        return IDM(model)
    raise FitError(
        f"model must be IDMParams, IDM or FixedBody, got {type(model).__name__}"
    )


def _from_idm(idm: IDM, like):
    if isinstance(like, IDM):
        return idm
    if isinstance(like, FixedBody):
        return FixedBody(idm.params)
    return idm.params


def _make_specs(idm: IDM, free: Sequence[str]) -> tuple[_Spec, ...]:
    if isinstance(free, str):
        free = (free,)
    free = tuple(free)
    if not free:
        raise FitError("no free parameters: name at least one, e.g. free=('alpha', 'beta')")
    dup = sorted({n for n in free if free.count(n) > 1})
    if dup:
        raise FitError(f"free parameter(s) named twice: {', '.join(dup)}")
    specs = []
    for name in free:
        if not isinstance(name, str):
            raise FitError(f"free parameter names must be strings, got {name!r}")
        if "." in name:
            ename, field = name.split(".", 1)
            idx = [i for i, e in enumerate(idm.effects) if getattr(e, "name", None) == ename]
            if not idx:
                have = [getattr(e, "name", type(e).__name__) for e in idm.effects]
                raise FitError(
                    f"free parameter {name!r}: the model has no effect named {ename!r} "
                    f"(its effects: {have or 'none'}); compose it with IDM(params, effects=...)"
                )
            if len(idx) > 1:
                raise FitError(f"free parameter {name!r}: the model has several {ename!r} effects")
            eff = idm.effects[idx[0]]
            if field not in {f.name for f in dataclasses.fields(eff)}:
                raise FitError(
                    f"free parameter {name!r}: effect {ename!r} has no field {field!r} "
                    f"(fields: {[f.name for f in dataclasses.fields(eff)]})"
                )
            start = _concrete_float(getattr(eff, field), name)
            info = getattr(type(eff), "param_info", {}) or {}
            if field in info:
                transform, typical = info[field]
            else:
                transform, typical = ("log" if start > 0 else "linear"), abs(start) or 1.0
            if transform not in ("log", "linear"):
                raise FitError(f"{type(eff).__name__}.param_info[{field!r}]: transform "
                               f"{transform!r} must be 'log' or 'linear'")
            specs.append(_new_spec(name, idx[0], field, transform, float(typical), start))
            continue
        if name not in PARAMETER_TABLE:
            raise FitError(
                f"free parameter {name!r} is unknown: use MODEL.md's symbols "
                f"({', '.join(PARAMETER_TABLE)}) or 'EFFECTNAME.FIELD' for an effect"
            )
        start = _concrete_float(getattr(idm.params, name), name)
        if name in SIGNED_SYMBOLS:
            scale = abs(start) or abs(PARAMETER_TABLE[name][0]) or 1.0
            specs.append(_new_spec(name, -1, name, "linear", scale, start))
        else:
            specs.append(_new_spec(name, -1, name, "log", abs(PARAMETER_TABLE[name][0]), start))
    return tuple(specs)


def _new_spec(name, effect, field, transform, scale, start):
    if transform == "log":
        if not start > 0:
            raise FitError(
                f"free parameter {name!r} starts at {start!r}, but it is fitted in log "
                f"space (it must stay positive): give it a positive start value"
            )
        scale = scale if scale > 0 else start
    elif not scale > 0:
        scale = 1.0
    return _Spec(name, effect, field, transform, float(scale))


def _concrete_float(x, name) -> float:
    try:
        v = float(np.asarray(x))
    except Exception as exc:
        raise FitError(f"the start value of {name!r} must be a concrete number") from exc
    if not math.isfinite(v):
        raise FitError(f"the start value of {name!r} is {v}: give a finite start")
    return v


# ---------------------------------------------------------------------------------------
# The problem: a pytree that holds the data, so one compiled fit serves many data sets.


class _Problem(eqx.Module):
    model: IDM
    scales: jax.Array  # (k,) transform scales: a leaf, so new start values do not recompile
    waveforms: tuple
    ts: tuple
    xs: tuple
    specs: tuple = eqx.field(static=True)
    kinds: tuple = eqx.field(static=True)
    cycles: tuple = eqx.field(static=True)
    max_steps: tuple = eqx.field(static=True)
    config: SolverConfig = eqx.field(static=True)

    def to_model(self, y) -> IDM:
        vals = [self.scales[i] * (jnp.exp(y[i]) if s.transform == "log" else y[i])
                for i, s in enumerate(self.specs)]
        getters = tuple(self.specs)
        return eqx.tree_at(lambda m: tuple(s.get(m) for s in getters), self.model,
                           tuple(jnp.asarray(v, dtype=float) for v in vals))

    def predict(self, y) -> tuple:
        m = self.to_model(y)
        out = []
        for kind, w, cyc, ts, ms in zip(self.kinds, self.waveforms, self.cycles, self.ts,
                                        self.max_steps):
            if kind == "fixed_body":
                # effects of the PE, the amplifier and the sensor act in the rig too
                # (FixedBody applies only those with acts_on_fixed_body)
                pred = _simulate_fixed_jit(FixedBody(m.params, m.effects), w, cyc, ts,
                                           self.config, ms).x
            else:
                pred = _simulate_jit(m, w, cyc, ts, self.config, ms).x
            out.append(pred)
        return tuple(out)

    def residuals(self, y):
        res = []
        for pred, x in zip(self.predict(y), self.xs):
            r = jnp.where(jnp.isfinite(pred), pred - x, FAILED_PREDICTION)
            res.append(r / RESIDUAL_SCALE)
        return jnp.concatenate(res)


def _progress_tick(cost, n_batch=1):
    cost = np.asarray(cost)
    _BAR.tick(float(np.max(cost)) if cost.size else float("nan"))


class _ProgressBar:
    """A one-line progress display on stderr: LM linearisations done, cost, elapsed."""

    def __init__(self):
        self.active = False

    def start(self, label, max_steps):
        self.active, self.n, self.label, self.max = True, 0, label, max_steps
        self.t0 = time.perf_counter()

    def tick(self, cost):
        if not self.active:
            return
        self.n += 1
        frac = min(self.n / max(self.max, 1), 1.0)
        bar = "#" * int(20 * frac) + "-" * (20 - int(20 * frac))
        sys.stderr.write(
            f"\r{self.label} [{bar}] step {self.n:3d} (max {self.max})  "
            f"rms residual {math.sqrt(max(cost, 0.0)) * RESIDUAL_SCALE:.3e} m  "
            f"{time.perf_counter() - self.t0:6.1f} s"
        )
        sys.stderr.flush()

    def stop(self):
        if self.active:
            sys.stderr.write("\n")
            sys.stderr.flush()
        self.active = False


_BAR = _ProgressBar()


def _residual(y, problem: _Problem):
    """The residual vector handed to optimistix: ``fn(y, args)`` with args = problem."""
    arrays, static = eqx.partition(problem, eqx.is_array)

    # A custom JVP whose rule builds the Jacobian in one jacfwd pass (see the module
    # docstring). The data enter as a primal argument whose tangent is ignored: the
    # residual is differentiated with respect to y only.
    @jax.custom_jvp
    def f(y, arrays):
        return eqx.combine(arrays, static).residuals(y)

    @f.defjvp
    def f_jvp(primals, tangents):
        y_, arr_ = primals
        t_, _ = tangents
        r, J = _value_and_jacfwd(eqx.combine(arr_, static).residuals, y_)
        # One host callback per linearisation; it prints only while a progress bar is
        # active, so the compiled fit is the same with and without `progress`.
        jax.debug.callback(_progress_tick, jnp.mean(r**2))
        return r, J @ t_

    return f(y, arrays)


def _value_and_jacfwd(fn, y):
    J, r = jax.jacfwd(lambda yy: (lambda v: (v, v))(fn(yy)), has_aux=True)(y)
    return r, J


def _solver(rtol, atol, solver):
    """The optimistix least-squares solver of a fit: `solver` if given, else LM."""
    if solver is not None:
        if not isinstance(solver, optx.AbstractLeastSquaresSolver):
            raise FitError(f"solver must be an optimistix least-squares solver (e.g. "
                           f"optimistix.Dogleg(rtol=1e-8, atol=1e-4)), got "
                           f"{type(solver).__name__}")
        return solver
    return optx.LevenbergMarquardt(rtol=float(rtol), atol=float(rtol if atol is None else atol))


@eqx.filter_jit
def _run(y0, problem: _Problem, max_steps: int, solver):
    sol = optx.least_squares(_residual, solver, y0, problem, max_steps=max_steps, throw=False)
    r, J = _value_and_jacfwd(problem.residuals, sol.value)
    # predictions from the residuals (saves compiling another solve)
    preds, i = [], 0
    for x in problem.xs:
        preds.append(r[i:i + x.size] * RESIDUAL_SCALE + x)
        i += x.size
    preds = tuple(preds)
    return sol.value, sol.stats["num_steps"], sol.result._value, r, J, preds


# ---------------------------------------------------------------------------------------
# Public API


@dataclasses.dataclass
class FitResult:
    """The outcome of :func:`fit` (all quantities in SI units).

    `values`/`stderr` map each free name to its fitted value and standard error;
    `corr` is their correlation matrix (order `names`); `rmse` per recording [m];
    `jacobian` d(prediction)/d(parameter) in physical units (n x k); `cost` the sum of
    squared residuals [m^2]; `warnings` says what the data cannot determine.
    """

    model: Any
    values: dict[str, float]
    stderr: dict[str, float]
    corr: np.ndarray
    names: tuple[str, ...]
    rmse: dict[str, float]
    rmse_total: float
    residuals: dict[str, np.ndarray]
    predictions: dict[str, np.ndarray]
    jacobian: np.ndarray
    cost: float
    n_data: int
    n_iter: int
    success: bool
    warnings: list[str]
    cov: np.ndarray | None = None
    time_s: float = float("nan")
    start: dict[str, float] = dataclasses.field(default_factory=dict)

    def summary(self) -> str:
        lines = [f"fit of {len(self.names)} parameter(s) to {self.n_data} samples: "
                 f"rmse {self.rmse_total:.4g} m, {self.n_iter} LM steps, "
                 f"{'converged' if self.success else 'NOT converged'}"]
        for n in self.names:
            v, s = self.values[n], self.stderr[n]
            rel = abs(s / v) * 100 if v != 0 else float("inf")
            lines.append(f"  {n:>24s} = {v: .6g} +- {s:.3g} ({rel:.2g} %)")
        lines += [f"  warning: {w}" for w in self.warnings]
        return "\n".join(lines)


@dataclasses.dataclass
class ResidualInfo:
    """What :func:`residual_function` hands back beside the residual."""

    names: tuple[str, ...]
    problem: _Problem
    specs: tuple[_Spec, ...]
    template: Any

    def to_model(self, y):
        """The model (same type as the input) at transformed vector `y`."""
        return _from_idm(self.problem.to_model(jnp.asarray(y)), self.template)

    def to_values(self, y) -> dict[str, float]:
        return {s.name: float(s.from_y(y[i])) for i, s in enumerate(self.specs)}

    def to_y(self, values: dict[str, float]):
        return jnp.asarray([s.to_y(float(values[s.name])) for s in self.specs])

    @property
    def args(self):
        return self.problem


def _check_recordings(recordings) -> list[Recording]:
    if isinstance(recordings, Recording):
        recordings = [recordings]
    recordings = list(recordings)
    if not recordings:
        raise FitError("no recordings to fit: pass a list of idm_jax.io.Recording")
    for r in recordings:
        if not isinstance(r, Recording):
            raise FitError(f"expected idm_jax.io.Recording, got {type(r).__name__}")
        if r.experiment not in EXPERIMENTS:
            raise FitError(f"{r.name}: unknown experiment {r.experiment!r}; use {EXPERIMENTS}")
        if not np.all(np.isfinite(r.x)):
            raise FitError(f"{r.name}: x holds NaN or inf; clean the recording first")
    names = [r.name for r in recordings]
    if len(set(names)) != len(names):
        raise FitError(f"recording names must be unique (they key the results): {names}")
    return recordings


def _build_problem(model, recordings, free, config, progress=False):
    idm = _as_idm(model)
    recordings = _check_recordings(recordings)
    specs = _make_specs(idm, free)
    cfg = FIT_SOLVER if config is None else config
    if not isinstance(cfg, SolverConfig):
        raise FitError(f"config must be a SolverConfig, got {type(cfg).__name__}")
    ws, ts, xs, cyc, ms, kinds = [], [], [], [], [], []
    for r in recordings:
        w = r.waveform()
        c = r.cycles()
        ws.append(w)
        ts.append(jnp.asarray(r.t - r.t[0], dtype=float))
        xs.append(jnp.asarray(r.x, dtype=float))
        cyc.append(int(c))
        ms.append(step_budget(w, int(c), cfg))
        kinds.append(r.experiment)
    # exact exponents (p of the drives, n unless fitted) compiled into the solves
    cfg = with_folds(cfg, idm, ws, exclude=tuple(sp.name for sp in specs))
    structural = tuple(dataclasses.replace(sp, scale=1.0) for sp in specs)
    problem = _Problem(model=idm, scales=jnp.asarray([sp.scale for sp in specs], dtype=float),
                       waveforms=tuple(ws), ts=tuple(ts), xs=tuple(xs),
                       specs=structural, kinds=tuple(kinds), cycles=tuple(cyc),
                       max_steps=tuple(ms), config=cfg)
    y0 = jnp.asarray([sp.to_y(sp.get(idm)) for sp in specs], dtype=float)
    return problem, y0, recordings, specs


def residual_function(model, recordings, free, *, config=None):
    """The residual of a fit, for use with any optimistix least-squares solver.

    **Returns:** ``(fn, y0, info)``: ``fn(y, args) -> residuals`` (scaled by
    :data:`RESIDUAL_SCALE`, i.e. in micrometres), called with ``args = info.args``;
    `y0` the transformed start vector; `info` with ``to_model(y)``, ``to_values(y)``,
    ``to_y(values)`` and `names`.
    """
    problem, y0, _, specs = _build_problem(model, recordings, free, config)
    info = ResidualInfo(names=tuple(s.name for s in specs), problem=problem,
                        specs=specs, template=model)
    return _residual, y0, info


def _uncertainty(J, r, values, specs, names):
    """Standard errors, correlations and identifiability warnings from J at the optimum."""
    n, k = J.shape
    warn = []
    ssr = float(np.sum(r**2))
    dof = n - k
    if dof <= 0:
        warn.append(f"{n} samples for {k} parameters: no degrees of freedom left for "
                    f"standard errors")
        sigma2 = float("nan")
    else:
        sigma2 = ssr / dof
    # Scale columns by the parameter's own magnitude so singular values compare.
    D = np.array([abs(values[s.name]) if s.transform == "log" else s.scale for s in specs])
    D = np.where(D > 0, D, 1.0)
    Jn = J * D[None, :]
    col = np.linalg.norm(Jn, axis=0)
    dead = [names[j] for j in range(k) if not col[j] > 0]
    if dead:
        warn.append(f"the data carry no information about {', '.join(dead)} (the "
                    f"prediction does not change with them): fix them or add recordings "
                    f"that excite them")
    U, s, Vt = np.linalg.svd(Jn, full_matrices=False)
    smax = s[0] if s.size else 0.0
    tiny = s <= max(smax, 1e-300) * 1e-13
    s_inv = np.where(tiny, 0.0, 1.0 / np.where(tiny, 1.0, s))
    cov_n = (Vt.T * s_inv**2) @ Vt * sigma2
    cov = cov_n * D[:, None] * D[None, :]
    # Directions the data do not see at all: infinite variance.
    for j in np.flatnonzero(tiny):
        for i in np.flatnonzero(np.abs(Vt[j]) > 1e-3):
            cov[i, i] = np.inf
    std = np.sqrt(np.clip(np.diag(cov), 0.0, np.inf))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(std, std)
    corr[~np.isfinite(corr)] = np.nan
    np.fill_diagonal(corr, 1.0)
    cond = float(smax / s[-1]) if s.size and s[-1] > 0 else float("inf")
    if cond > COND_WARN and k > 1:
        parts = []
        for j in range(k - 1, -1, -1):
            if not (s[j] > 0 and smax / s[j] > COND_WARN):
                break
            v = Vt[j]
            big = np.argsort(-np.abs(v))
            big = [i for i in big if abs(v[i]) > 0.3] or [int(big[0])]
            combo = " ".join(f"{v[i]:+.2f}*{names[i]}" for i in big)
            parts.append(f"{', '.join(names[i] for i in big)} (direction {combo})")
        warn.append(
            f"near-singular Gauss-Newton matrix (condition number of J^T J "
            f"{cond**2:.2g}): the data cannot separate " + "; ".join(parts)
            + ". Their standard errors are not meaningful: fix some of them, or add "
            "recordings that excite them differently"
        )
    pairs = [(names[i], names[j], corr[i, j]) for i in range(k) for j in range(i + 1, k)
             if np.isfinite(corr[i, j]) and abs(corr[i, j]) > CORR_WARN]
    if pairs:
        warn.append("strongly correlated estimates (the data trade one for the other): "
                    + ", ".join(f"{a}/{b} (corr {c:+.4f})" for a, b, c in pairs))
    loose = [names[i] for i in range(k)
             if np.isfinite(std[i]) and values[names[i]] != 0 and std[i] > abs(values[names[i]])]
    if loose:
        warn.append(f"standard error larger than the value for {', '.join(loose)}: the "
                    f"data do not determine them")
    return {n_: float(x) for n_, x in zip(names, std)}, corr, cov, warn


def _result(model, problem, recordings, specs, y, n_iter, code, r, J, preds, t_el, y0):
    names = tuple(s.name for s in specs)
    y = np.asarray(y)
    values = {s.name: float(s.from_y(y[i])) for i, s in enumerate(specs)}
    start = {s.name: float(s.from_y(y0[i])) for i, s in enumerate(specs)}
    r = np.asarray(r) * RESIDUAL_SCALE
    J = np.asarray(J) * RESIDUAL_SCALE
    dv = np.array([s.dvalue_dy(values[s.name]) for s in specs])
    J_phys = J / dv[None, :]
    stderr, corr, cov, warn = _uncertainty(J_phys, r, values, specs, names)
    res, prd, rmse = {}, {}, {}
    i = 0
    for rec, p in zip(recordings, preds):
        m = len(rec)
        res[rec.name] = r[i:i + m]
        prd[rec.name] = np.asarray(p)
        rmse[rec.name] = float(np.sqrt(np.mean(r[i:i + m] ** 2)))
        i += m
    code = int(code)
    success = code == 0
    if not success:
        msg = optx.RESULTS._index_to_message[code] if hasattr(
            optx.RESULTS, "_index_to_message") else str(code)
        if n_iter >= 0:
            warn.insert(0, f"Levenberg-Marquardt did not converge after {n_iter} steps "
                           f"({msg or 'result code ' + str(code)}); raise max_steps or "
                           f"start closer")
    if not np.all(np.isfinite(r)) or np.any(np.abs(r) >= FAILED_PREDICTION * 0.999):
        warn.append("the ODE solver failed for some samples at the optimum (non-physical "
                    "parameters?); the fit is not trustworthy")
        success = False
    if all(k == "fixed_body" for k in problem.kinds) and any(
            not getattr(e, "acts_on_fixed_body", False) for e in problem.model.effects):
        warn.append("effects of the main body or the track are ignored for fixed_body "
                    "recordings")
    fitted = problem.to_model(jnp.asarray(y))
    return FitResult(
        model=_from_idm(fitted, model), values=values, stderr=stderr, corr=corr,
        names=names, rmse=rmse, rmse_total=float(np.sqrt(np.mean(r**2))), residuals=res,
        predictions=prd, jacobian=J_phys, cost=float(np.sum(r**2)), n_data=int(r.size),
        n_iter=int(n_iter), success=success, warnings=warn, cov=cov, time_s=t_el,
        start=start,
    )


def _start_y(specs, y0, start):
    if start is None:
        return y0
    if isinstance(start, dict):
        unknown = set(start) - {s.name for s in specs}
        if unknown:
            raise FitError(f"start names {sorted(unknown)} are not among the free parameters")
        for s in specs:
            if s.name in start and s.transform == "log" and not float(start[s.name]) > 0:
                raise FitError(f"start value of {s.name!r} must be positive (log space)")
        return jnp.asarray([s.to_y(float(start[s.name])) if s.name in start else y0[i]
                            for i, s in enumerate(specs)])
    start = np.asarray(start, dtype=float)
    if start.shape != (len(specs),):
        raise FitError(f"start must hold {len(specs)} physical values, got {start.shape}")
    return jnp.asarray([s.to_y(float(v)) for s, v in zip(specs, start)])


def fit(model, recordings, free, *, config=None, max_steps: int = 50, rtol: float = 1e-8,
        progress: bool = False, throw: bool = True, start=None,
        atol: float | None = None, solver=None) -> FitResult:
    """Fit the free parameters of `model` to `recordings` by Levenberg-Marquardt.

    **Arguments:**

    - `model`: :class:`IDMParams`, :class:`IDM` (with effects) or :class:`FixedBody`;
      its values are the start and the fixed constants.
    - `recordings`: list of :class:`idm_jax.io.Recording` ('stepping' recordings compare
      the simulated sensor reading `traj.x`, 'fixed_body' ones the PE end `x_p`).
    - `free`: names to fit: MODEL.md symbols or ``"EFFECTNAME.FIELD"``.
    - `config`: :class:`SolverConfig` for the ODE solves (default :data:`FIT_SOLVER`:
      Tsit5, rtol = atol = 1e-8, forward-mode adjoint).
    - `max_steps`, `rtol`, `atol`: LM step limit and tolerances (`atol` defaults to
      `rtol`). The LM stops when an accepted step changes every parameter by less than
      ``atol + rtol |y|`` (y: the transformed parameters, O(1)) and every residual by
      less than ``atol + rtol |r|`` (r in micrometres): ``atol=1e-4`` stops once no
      sample moves by 0.1 nm.
    - `solver`: another optimistix least-squares solver instead of Levenberg-Marquardt
      (then `rtol`/`atol` are its own). ``optimistix.Dogleg(rtol=1e-8, atol=1e-4)``
      reached the same optima in 5-7 steps where LM took 10-45 (benchmarks/RESULTS.md,
      "Session 5"); LM stays the default (the diagnosis is calibrated with it).
    - `progress`: print a progress line per LM step on stderr.
    - `throw`: raise :class:`FitError` when the fit fails outright (the ODE solver fails
      at the optimum); a fit that only hits `max_steps` warns instead.
    - `start`: optional start values (dict name -> value) overriding the model's.

    **Returns:** a :class:`FitResult`.
    """
    problem, y0, recordings, specs = _build_problem(model, recordings, free, config, progress)
    y0 = _start_y(specs, y0, start)
    t0 = time.perf_counter()
    if progress:
        _BAR.start("fit", max_steps)
    try:
        y, n_iter, code, r, J, preds = _run(y0, problem, int(max_steps),
                                            _solver(rtol, atol, solver))
        y = np.asarray(y)
    finally:
        _BAR.stop()
    t_el = time.perf_counter() - t0
    res = _result(model, problem, recordings, specs, y, int(n_iter), code, r, J,
                  preds, t_el, np.asarray(y0))
    if throw and not np.all(np.isfinite(res.rmse_total)):
        raise FitError("the fit failed: " + "; ".join(res.warnings))
    if throw and any("ODE solver failed" in w for w in res.warnings):
        raise FitError("the fit failed: " + "; ".join(res.warnings))
    return res


def _stack(trees):
    return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)


def fit_batch(model, recording_lists, free, *, starts=None, config=None,
              max_steps: int = 50, rtol: float = 1e-8, progress: bool = False,
              throw: bool = False, mesh=None, atol: float | None = None,
              solver=None) -> list[FitResult]:
    """Fit many independent data sets in ONE vmapped, jitted call, sharded over devices.

    `recording_lists` is a list of B recording lists (one per independent fit), each
    with the same structure: the same number of recordings, experiments, sample counts
    and drive type (their data, sample times and drive parameters may differ). `starts`
    optionally gives B start points (a list of dicts name -> value, or a (B, k) array of
    physical values); the default starts every fit at `model`'s values. `max_steps`,
    `rtol`, `atol` and `solver` as in :func:`fit` (a vmapped loop runs until its slowest
    fit stops: a solver that needs fewer steps shortens every fit of the batch).

    The B fits are split over `mesh` (default :func:`idm_jax.batch_mesh`: every device
    JAX sees, axis ``"batch"``) with :func:`idm_jax.sharded_vmap`: each device runs the
    vmapped Levenberg-Marquardt of its share of the fits, with its own iteration loop
    (a device stops when its slowest fit has converged). B is padded to a multiple of
    the device count by repeating the last fit, and the padding is dropped. On one
    device this is the plain ``jit(vmap(fit))``.

    **Returns:** a list of B :class:`FitResult` (in order); `time_s` of each is the
    wall time of the whole batch.
    """
    recording_lists = [list(rl) if not isinstance(rl, Recording) else [rl]
                       for rl in recording_lists]
    if not recording_lists:
        raise FitError("fit_batch needs at least one recording list")
    built = [_build_problem(model, rl, free, config, progress) for rl in recording_lists]
    p0 = built[0][0]
    shapes0 = [x.shape for x in p0.xs]
    for b, (p, _, rl, _s) in enumerate(built):
        if (p.kinds != p0.kinds or p.cycles != p0.cycles
                or [x.shape for x in p.xs] != shapes0
                or jax.tree.structure(p.waveforms) != jax.tree.structure(p0.waveforms)):
            raise FitError(
                f"fit_batch: recording list {b} differs in structure from list 0 "
                f"(number of recordings, experiments, sample counts, drive type or cycles "
                f"must match); fit it separately with fit()"
            )
    ms = tuple(max(b[0].max_steps[i] for b in built) for i in range(len(p0.max_steps)))
    # one compiled program for every fit: the exact exponents they all share
    cfg = dataclasses.replace(p0.config, fold=common_folds([b[0].config for b in built]))
    problems = [dataclasses.replace(b[0], max_steps=ms, config=cfg) for b in built]
    if starts is None:
        Y0 = jnp.stack([b[1] for b in built])
    elif isinstance(starts, (list, tuple)) and starts and isinstance(starts[0], dict):
        if len(starts) != len(built):
            raise FitError(f"starts has {len(starts)} entries for {len(built)} fits")
        Y0 = jnp.stack([_start_y(b[3], b[1], s) for b, s in zip(built, starts)])
    else:
        S = np.asarray(starts, dtype=float)
        if S.shape != (len(built), len(p0.specs)):
            raise FitError(f"starts must be ({len(built)}, {len(p0.specs)}), got {S.shape}")
        Y0 = jnp.stack([_start_y(b[3], b[1], s) for b, s in zip(built, S)])
    arrays, static = eqx.partition(problems, eqx.is_array)
    stacked = _stack(arrays)
    static0 = static[0]
    t0 = time.perf_counter()
    if progress:
        # under vmap the progress callback fires once per fit of the batch and LM step
        _BAR.start(f"fit_batch ({len(built)} fits)", max_steps * len(built))
    try:
        out = sharded_vmap(_fit_lane, (Y0, stacked), (static0,),
                           (int(max_steps), _solver(rtol, atol, solver)), mesh=mesh,
                           manual=False)
        out = jax.tree.map(np.asarray, out)
    finally:
        _BAR.stop()
    t_el = time.perf_counter() - t0
    y, n_iter, code, r, J, preds = out
    results = []
    for b, (p, y0, rl, specs) in enumerate(built):
        res = _result(model, p, rl, specs, y[b], int(n_iter[b]), code[b], r[b], J[b],
                      tuple(pp[b] for pp in preds), t_el, np.asarray(Y0[b]))
        if throw and not res.success:
            raise FitError(f"fit {b} of the batch failed: " + "; ".join(res.warnings))
        results.append(res)
    return results


def _fit_lane(y0, arr, static, max_steps, solver):
    """One fit of a batch: the lane function that :func:`sharded_vmap` vmaps and shards."""
    return _run(y0, eqx.combine(arr, static), max_steps, solver)




# ---------------------------------------------------------------------------------------
# Quasi-static Bouc-Wen: the PE far below its resonance (real actuator data at ~1 Hz)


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
QS_PARAMS = {"d33": ("log", 1e-7), "alpha": ("linear", 0.1), "beta": ("linear", 1e-3),
             "gamma": ("linear", 1e-3), "x0": ("linear", 1e-6)}


def _qs_residual(y, args):
    V, x, mask, fixed, names, scales = args
    vals = dict(fixed)
    for i, n in enumerate(names):
        vals[n] = scales[i] * (jnp.exp(y[i]) if QS_PARAMS[n][0] == "log" else y[i])
    pred, _ = quasi_static_bouc_wen(V, vals["d33"], vals["alpha"], vals["beta"], vals["gamma"],
                                    vals["x0"])
    return jnp.where(mask, pred - x, 0.0) / RESIDUAL_SCALE


@functools.partial(jax.jit, static_argnames=("names", "max_steps"))
def _qs_run(y0, V, x, mask, fixed, names, scales, max_steps, rtol):
    solver = optx.LevenbergMarquardt(rtol=rtol, atol=rtol)
    args = (V, x, mask, fixed, names, scales)
    sol = optx.least_squares(_qs_residual, solver, y0, args, max_steps=max_steps, throw=False)
    r = _qs_residual(sol.value, args)
    J = jax.jacfwd(_qs_residual)(sol.value, args)
    return sol.value, sol.stats["num_steps"], sol.result._value, r, J


def fit_quasi_static(V, x, start: dict, free=("d33", "alpha", "beta", "gamma", "x0"), *,
                     mask=None, max_steps: int = 100, rtol: float = 1e-10) -> FitResult:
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
        raise FitError(f"unknown quasi-static parameter(s) {sorted(unknown)}; "
                       f"use {list(QS_PARAMS)}")
    specs = []
    for n in free:
        tr, typ = QS_PARAMS[n]
        specs.append(_new_spec(n, -1, n, tr, typ if tr == "log" else
                               (abs(float(start[n])) or typ), float(start[n])))
    scales = jnp.asarray([s.scale for s in specs])
    y0 = jnp.asarray([s.to_y(float(start[s.name])) for s in specs])
    fixed = {k: jnp.asarray(float(v)) for k, v in start.items() if k not in free}
    t0 = time.perf_counter()
    y, n_iter, code, r, J = _qs_run(y0, V, x, mask, fixed, free, scales, int(max_steps),
                                    float(rtol))
    t_el = time.perf_counter() - t0
    y = np.asarray(y)
    m = np.asarray(mask)
    r = np.asarray(r)[m] * RESIDUAL_SCALE
    J = np.asarray(J)[m] * RESIDUAL_SCALE
    values = {s.name: float(s.from_y(y[i])) for i, s in enumerate(specs)}
    dv = np.array([s.dvalue_dy(values[s.name]) for s in specs])
    J_phys = J / dv[None, :]
    stderr, corr, cov, warn = _uncertainty(J_phys, r, values, specs, free)
    allv = {**{k: float(v) for k, v in start.items()}, **values}
    pred = np.asarray(quasi_static_bouc_wen(V, allv["d33"], allv["alpha"], allv["beta"],
                                            allv["gamma"], allv["x0"])[0])
    if int(code) != 0:
        warn.insert(0, f"Levenberg-Marquardt did not converge in {int(n_iter)} steps")
    return FitResult(
        model=allv, values=values, stderr=stderr, corr=corr, names=free,
        rmse={"fit": float(np.sqrt(np.mean(r**2)))}, rmse_total=float(np.sqrt(np.mean(r**2))),
        residuals={"fit": r}, predictions={"all": pred}, jacobian=J_phys,
        cost=float(np.sum(r**2)), n_data=int(r.size), n_iter=int(n_iter),
        success=int(code) == 0, warnings=warn, cov=cov, time_s=t_el,
        start={k: float(start[k]) for k in free},
    )


__all__ = [
    "FIT_SOLVER",
    "FitError",
    "FitResult",
    "RESIDUAL_SCALE",
    "ResidualInfo",
    "fit",
    "fit_batch",
    "fit_quasi_static",
    "quasi_static_bouc_wen",
    "residual_function",
]
