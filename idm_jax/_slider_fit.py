r"""Least squares of the spring–slider's friction law on force records.

The residual is the predicted minus the measured (despiked) spring force [mN] over the
weighed samples of every segment (:mod:`idm_jax._slider_events`): a slip-by-slip
prediction, each segment started from the state the measured force gives at rest. The
problem is an :class:`idm_jax.fit.AbstractProblem` solved by the package's batched
Levenberg–Marquardt (:func:`idm_jax.fit._solve.solve_batch`); standard errors and
identifiability warnings come from the same statistics as every other fit.

Positive constants are fitted in log space; the aging strength `b` linearly.
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._slider_events import despike, segments, stick_noise
from ._slider_model import (
    SLIDER_FRICTION,
    SliderFriction,
    SliderRig,
    at_rest,
    sliding,
    spring_force_batch,
)
from .fit._problem import LOG_BOUND, AbstractProblem
from .fit._solve import default_solver, solve_batch, stack
from .fit._specs import FitError, Spec
from .fit._stats import bic, robust_stderr, uncertainty

#: residuals in millinewtons
SCALE = 1e-3
LINEAR = ("b",)  # may be zero; the creep strength a is positive (log space)
LUGRE = ("mu_s", "mu_k", "v_s", "sigma0", "sigma1", "sigma2")
AGING = ("b", "D_c")
CREEP = ("a", "v_c")


@dataclasses.dataclass
class SliderRun:
    """One force record of a spring–slider and its rig (SI units)."""

    name: str
    t: np.ndarray
    F: np.ndarray  # measured spring force [N]
    # (set on creation: Fd the despiked force, segs and slips its segments and slips,
    # noise its noise as a fit sees it [N])
    m: float
    N: float
    k: float
    v_d: float
    role: str = "fit"  # "fit" or "validate"

    def __post_init__(self):
        for key in ("m", "N", "k", "v_d"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise FitError(f"{self.name}: the rig constant {key} must be a positive number")
        self.Fd = despike(self.F)
        self.segs, self.slips = segments(self.t, self.Fd)
        self.noise = stick_noise(self.t, self.Fd, self.slips)


def _pad(rows, fill):
    L = max(len(r) for r in rows)
    return np.stack(
        [np.concatenate([r, np.full(L - len(r), r[-1] if fill is None else fill)]) for r in rows]
    )


class _RunData(eqx.Module):
    ts: jax.Array  # (S, L)
    F: jax.Array  # (S, L)
    w: jax.Array  # (S, L)
    F0: jax.Array  # (S,)
    age: jax.Array  # (S,)
    steady: jax.Array  # (S,) 1.0 for a steady start
    rig: SliderRig


#: samples on either side of a stick segment's start over which its force is read
START_HALF_WINDOW = 20


def _start_force(run: SliderRun, seg) -> float:
    """The force at a segment's start: for a start at rest, the value at that instant of
    a straight line fitted to the loading ramp around it (the noise of one sample would
    otherwise offset the whole prediction); the despiked sample for a steady start."""
    if seg.kind != "stick":
        return float(run.Fd[seg.start])
    a = max(seg.start - START_HALF_WINDOW, 0)
    b = min(seg.start + START_HALF_WINDOW + 1, len(run.t))
    for p, q in run.slips:  # stay inside the stick phase
        if p < seg.start < q or q <= seg.start:
            a = max(a, q + 1)
        if p > seg.start:
            b = min(b, p)
    if b - a < 3:
        return float(run.Fd[seg.start])
    tt = run.t[a:b] - run.t[seg.start]
    coef = np.polyfit(tt, run.Fd[a:b], 1)
    return float(coef[1])


def _run_data(run: SliderRun) -> _RunData:
    ts, Fs, ws, F0, age, steady = [], [], [], [], [], []
    for s in run.segs:
        ts.append(run.t[s.start : s.stop])
        Fs.append(run.Fd[s.start : s.stop])
        w = np.zeros(s.stop - s.start)
        w[s.weigh_from - s.start :] = 1.0
        ws.append(w)
        F0.append(_start_force(run, s))
        age.append(s.age)
        steady.append(1.0 if s.kind == "steady" else 0.0)
    n = len(ts)
    full = lambda v: jnp.full((n,), float(v))  # noqa: E731
    return _RunData(
        ts=jnp.asarray(_pad(ts, None)),
        F=jnp.asarray(_pad(Fs, 0.0)),
        w=jnp.asarray(_pad(ws, 0.0)),
        F0=jnp.asarray(F0),
        age=jnp.asarray(age),
        steady=jnp.asarray(steady),
        rig=SliderRig(m=full(run.m), N=full(run.N), k=full(run.k), v_d=full(run.v_d)),
    )


def _predict_run(fr: SliderFriction, d: _RunData):
    def y0(F0, age, steady, rig):
        return jnp.where(steady > 0, sliding(F0, rig, fr), at_rest(F0, age, rig, fr))

    Y0 = jax.vmap(y0)(d.F0, d.age, d.steady, d.rig)
    F, ok = spring_force_batch(fr, d.rig, Y0, d.ts)
    return F, ok


class SliderProblem(AbstractProblem):
    """The slider's friction fitted to force records (see the module docstring)."""

    runs: tuple  # of _RunData
    base: jax.Array  # (n,) every friction constant (SLIDER_FRICTION order)
    stretch: jax.Array
    specs: tuple = eqx.field(static=True)  # the fit layer's Spec of each free constant

    @property
    def free(self) -> tuple:
        return tuple(s.name for s in self.specs)

    def friction(self, y) -> SliderFriction:
        vals = {n: self.base[i] for i, n in enumerate(SLIDER_FRICTION)}
        for j, sp in enumerate(self.specs):
            yj = jnp.clip(y[j], -LOG_BOUND, LOG_BOUND) if sp.transform == "log" else y[j]
            vals[sp.name] = sp.from_y(yj)
        return SliderFriction(**vals)

    def predict(self, y):
        fr = self.friction(y)
        return tuple(_predict_run(fr, d) for d in self.runs)

    def residuals(self, y):
        out = []
        for (F, ok), d in zip(self.predict(y), self.runs):
            r = d.w * (F - d.F) / SCALE
            bad = ~ok[:, None]
            out.append(jnp.where(bad, d.w * 1e3, r).ravel())
        return jnp.concatenate(out)

    @property
    def n_data(self) -> int:
        return int(sum(d.F.size for d in self.runs))

    @property
    def n_fitted(self) -> int:
        return int(sum(int(np.sum(np.asarray(d.w) > 0)) for d in self.runs))


@eqx.filter_jit
def _costs(Y, prob: SliderProblem):
    """The sum of squares at every row of `Y` (a screen of starts), one program."""
    return jax.vmap(lambda y: jnp.sum(prob.residuals(y) ** 2))(Y)


@eqx.filter_jit
def _predict(y, prob: SliderProblem):
    return prob.predict(y)


def build(runs, free, friction: SliderFriction, starts=None):
    """A :class:`SliderProblem` and the (B, k) start vectors of `starts` (dicts)."""
    base = friction.to_floats()
    specs = tuple(
        Spec(n, -1, n, "linear", 0.01)
        if n in LINEAR
        else Spec(n, -1, n, "log", base[n] if base[n] > 0 else 1.0)
        for n in free
    )
    prob = SliderProblem(
        runs=tuple(_run_data(r) for r in runs),
        base=jnp.asarray([base[n] for n in SLIDER_FRICTION]),
        stretch=jnp.ones(len(free)),
        specs=specs,
    )
    pts = [base] if starts is None else [{**base, **s} for s in starts]
    Y0 = np.array([[float(sp.to_y(p[sp.name])) for sp in specs] for p in pts])
    return prob, Y0


@dataclasses.dataclass
class SliderFit:
    """A fitted friction law: values, standard errors (a sandwich over the segments, so
    that the correlated residual within one slip counts once), residuals per run [N]."""

    friction: SliderFriction
    free: tuple
    values: dict
    stderr: dict
    rmse: dict  # run name -> RMSE of the weighed samples [N]
    rmse_total: float
    ssr: float
    n: int
    bic: float
    warnings: list
    converged: bool
    residuals: dict  # run name -> per-sample residual (NaN where not weighed)


def _rmse(prob, y, runs):
    """Per run: RMSE [N] of the weighed samples, and the residual on the record's own
    samples (NaN where not weighed or not predicted)."""
    per, res = {}, {}
    tot, cnt = 0.0, 0
    for (F, ok), d, run in zip(_predict(jnp.asarray(y), prob), prob.runs, runs):
        F, w, Fm, ok = np.asarray(F), np.asarray(d.w), np.asarray(d.F), np.asarray(ok)
        r = np.where((w > 0) & ok[:, None], F - Fm, np.nan)
        on_record = np.full(len(run.t), np.nan)
        for i, sg in enumerate(run.segs):
            on_record[sg.start : sg.stop] = r[i, : sg.stop - sg.start]
        ss = float(np.nansum(r**2))
        c = int(np.sum(w > 0))
        per[run.name] = math.sqrt(ss / max(c, 1)) if ok.all() else float("inf")
        res[run.name] = on_record
        tot, cnt = tot + ss, cnt + c
    return per, math.sqrt(tot / max(cnt, 1)), res


def fit_friction(runs, free=LUGRE, friction=None, starts=None, *, max_steps=40) -> SliderFit:
    """Fit the constants `free` of the slider's friction law to `runs` (fit role).

    `friction`: the start and the constants not fitted (default: from the slips'
    statistics, :func:`first_guess`); `starts`: further start points (dicts), screened
    by their residual, the best refined.
    """
    fit_runs = [r for r in runs if r.role == "fit"]
    if not fit_runs:
        raise FitError("the spring-slider fit needs at least one recording with role 'fit'")
    friction = first_guess(fit_runs) if friction is None else friction
    pts = [{}] + list(starts or [])
    prob, Y0 = build(fit_runs, free, friction, pts)
    if len(pts) > 1:  # screen: one residual per start, the best refined
        cost = np.asarray(_costs(jnp.asarray(Y0), prob))
        Y0 = Y0[[int(np.argmin(np.where(np.isfinite(cost), cost, np.inf)))]]
    out = solve_batch(jnp.asarray(Y0), stack([prob]), default_solver(1e-5), max_steps=max_steps)
    y = out.y[0]
    fr = prob.friction(jnp.asarray(y))
    values = {n: float(getattr(fr, n)) for n in free}
    J, r = np.asarray(out.J[0]) * SCALE, np.asarray(out.r[0]) * SCALE  # N
    specs = prob.specs
    dv = np.array([sp.dvalue_dy(values[sp.name]) for sp in specs])
    rows = np.concatenate([np.asarray(d.w).ravel() > 0 for d in prob.runs])
    Jp = J / dv[None, :]
    _, _, _, warn = uncertainty(Jp[rows], r[rows], values, specs, list(free))
    # the residual of one slip is correlated (its timing), those of two slips are not:
    # the sandwich over segments (a block per segment)
    blocks, off = [], 0
    for d in prob.runs:
        S, L = d.F.shape
        blocks += [np.arange(off + i * L, off + (i + 1) * L) for i in range(S)]
        off += S * L
    se = robust_stderr(Jp, r, blocks) if len(blocks) > len(free) else np.full(len(free), np.inf)
    std = {n: float(x) for n, x in zip(free, se)}
    per, total, res = _rmse(prob, y, fit_runs)
    n = prob.n_fitted
    ssr = float(np.sum(r**2))
    return SliderFit(
        friction=fr,
        free=tuple(free),
        values=values,
        stderr=std,
        rmse=per,
        rmse_total=total,
        ssr=ssr,
        n=n,
        bic=bic(ssr, n, len(free)),
        warnings=warn,
        converged=int(out.code[0]) == 0,  # optimistix's code: 0 = converged
        residuals=res,
    )


def predict_rmse(friction: SliderFriction, runs) -> tuple[dict, float, dict]:
    """RMSE [N] of the slip-by-slip prediction of `runs` with `friction` (all samples
    that a fit would weigh)."""
    prob, Y0 = build(runs, (), friction)
    return _rmse(prob, np.zeros(0), runs)


def first_guess(runs) -> SliderFriction:
    """Friction levels from the slips: static from the peak forces, kinetic from the
    mean of peak and minimum (an undamped slip drops the force by $2(F_s - F_c)$)."""
    peaks, lows = [], []
    for r in runs:
        for a, b in r.slips:
            peaks.append(r.Fd[a] / r.N)
            lows.append(r.Fd[b] / r.N)
    if peaks:
        mu_s, mu_c = float(np.median(peaks)), float(np.median((np.array(peaks) + lows) / 2))
    else:
        mu_s = float(np.median(np.concatenate([r.Fd / r.N for r in runs])))
        mu_c = 0.9 * mu_s
    m = float(np.median([r.m for r in runs]))
    return SliderFriction(
        mu_s=mu_s,
        mu_k=min(mu_c, 0.98 * mu_s),
        sigma1=half_critical(SLIDER_FRICTION["sigma0"][0], m),
        sigma2=1e-3,
    )


def half_critical(sigma0: float, m: float) -> float:
    r"""Bristle damping at half the critical value for a slider of mass `m` [kg] on a
    contact of stiffness `sigma0` [N/m]: $\sqrt{\sigma_0 m}$ [N s/m]."""
    return math.sqrt(sigma0 * m)
