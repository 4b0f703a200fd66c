r"""A fitting problem: data, drives, free parameters and the residual with its Jacobian.

The residual of a recording is the model's prediction minus the measurement, sample by
sample: the sensor reading of a simulated stepping run against `rec.x`, or the PE end
`x_p` of the fixed-body rig against `rec.x`, each recording simulated with its own drive
at its own sample times. Several recordings (of either experiment) are stacked.

The residual wraps the ODE solves in a `jax.custom_jvp` whose rule builds the whole
Jacobian with one `jax.jacfwd` (diffrax's forward mode inside): a Gauss-Newton step
costs one forward sensitivity solve with k tangents instead of a linearisation that is
re-run for every column. The problem is a pytree that holds the data as leaves, so one
compiled program serves every data set of the same *structure* (names, experiments,
sample counts), and a batch of problems can be vmapped.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._fold import with_folds
from .._model import IDM, FixedBody, QuasiStatic
from .._ode import DEFAULT_SOLVER
from .._rig import rig_form
from .._simulate import (
    TSIT5_SOLVER,
    SimulationError,
    SolverConfig,
    _simulate_fixed_jit,
    _simulate_jit,
    resolve_adjoint,
    simulate,
    simulate_fixed_body,
    step_budget,
)
from .._simulate_qs import _simulate_quasi_static_jit, simulate_quasi_static
from ..io import DRIVE_SOURCES, EXPERIMENTS, Recording
from ._specs import FitError, Spec, as_idm, from_idm, make_specs

#: Residuals are divided by this [m] inside the solver (they are O(1) in micrometres).
RESIDUAL_SCALE = 1e-6
#: Residual [m] that replaces a prediction the ODE solver could not produce (a failed
#: solve makes the step look very bad, so the solver rejects it and shrinks its step).
FAILED_PREDICTION = 1e-3
#: Bound of a log-space parameter's transformed value (e^40 ~ 2e17 times its scale).
LOG_BOUND = 40.0

#: The solver configuration used inside fits: diffrax's Tsit5 at rtol = atol = 1e-8 (the
#: shortest compile of a Jacobian program; see :class:`SolverConfig`) with the forward-
#: mode adjoint that a forward Jacobian needs.
FIT_SOLVER = dataclasses.replace(TSIT5_SOLVER, adjoint=diffrax.ForwardMode())


#: How a recording is simulated (:func:`recording_kind`): the model's rig form, the
#: public solve (checked arguments, :class:`SimulationError`) and its compiled core.
_FORMS = {
    "quasi_static": (QuasiStatic, simulate_quasi_static, _simulate_quasi_static_jit),
    "fixed_body": (FixedBody, simulate_fixed_body, _simulate_fixed_jit),
    "stepping": (IDM, simulate, _simulate_jit),
}


def recording_kind(recording: Recording, params) -> str:
    """``"quasi_static"``, ``"fixed_body"`` (the dynamic rig) or ``"stepping"``: how
    `recording` is simulated with `params` (its own constants applied)."""
    if rig_form(recording, params.replace(**recording.parameters)) == "quasi_static":
        return "quasi_static"
    return recording.experiment


def solve_kind(kind: str, model: IDM, waveform, cycles: int, ts, config, max_steps):
    """The compiled solve of `model` (its parameters and effects) in the form `kind`
    of :func:`recording_kind`, sampled at `ts` [s]: traceable (vmap, jacfwd)."""
    rig, _, solve = _FORMS[kind]
    return solve(rig(model.params, model.effects), waveform, cycles, ts, config, max_steps)


class AbstractProblem(eqx.Module):
    """A least-squares problem as the solver loop sees it (:mod:`._solve`).

    `residuals(y)` the residual vector [um] at the transformed parameters `y`; `n_data`
    its length; `stretch` the diagonal preconditioning (the solver's variable is
    ``y / stretch``). Data are leaves, so one compiled program serves every problem of
    the same structure.
    """

    stretch: eqx.AbstractVar[jax.Array]

    @abc.abstractmethod
    def residuals(self, y) -> jax.Array:
        """The residual vector at `y`."""

    @property
    @abc.abstractmethod
    def n_data(self) -> int:
        """The length of the residual vector."""

    @property
    def n_fitted(self) -> int:
        """How many residuals carry weight (the residual variance's count): `n_data`
        unless samples are only simulated (a validation window)."""
        return self.n_data


def offset_basis(wt, ts, mode: str):
    r"""The sensor-offset nuisance basis of recordings (rows): the weighted constant and,
    for ``"drift"``, the weighted linear drift $\tau = t/t_{end} - 1/2$; shape (..., q, n)."""
    cols = [wt]
    if mode == "drift":
        tau = ts / jnp.maximum(ts[..., -1:], 1e-300) - 0.5
        cols.append(wt * tau)
    return jnp.stack(cols, axis=-2)


def project_offset(r, wt, ts, mode: str):
    r"""`r` (m, n) minus its least-squares fit by the offset basis, row by row:
    $r - B^T (B B^T)^{-1} B r$ (the offset c0, and the drift c1, solved in closed form;
    the projection is linear, so the Jacobian of the projected residual is the projected
    Jacobian: variable projection)."""
    B = offset_basis(wt, ts, mode)
    G = jnp.einsum("mqn,mpn->mqp", B, B) + 1e-300 * jnp.eye(B.shape[-2])
    c = jnp.linalg.solve(G, jnp.einsum("mqn,mn->mq", B, r)[..., None])[..., 0]
    return r - jnp.einsum("mq,mqn->mn", c, B)


def offset_columns(recordings) -> np.ndarray:
    """The nuisance columns (n, q) of `recordings` stacked (zero outside a column's own
    recording): one per unknown offset and drift; (n, 0) when every zero is known."""
    n = sum(len(r) for r in recordings)
    cols, i = [], 0
    for rec in recordings:
        m = len(rec)
        if rec.sensor_offset != "none":
            ts = np.asarray(rec.t - rec.t[0], float)
            B = np.asarray(offset_basis(np.ones(m), ts, rec.sensor_offset))
            for b in B:
                c = np.zeros(n)
                c[i : i + m] = b
                cols.append(c)
        i += m
    return np.stack(cols, axis=1) if cols else np.zeros((n, 0))


class Problem(AbstractProblem):
    """Data, drives and free parameters of one fit (a pytree: data are leaves).

    Recordings of the same experiment, length and drive type form a *group*: their
    drives, times and data are stacked, and the group is simulated by one vmapped
    solve (one trace and compilation per group, not per recording). `order` maps each
    recording, in the caller's order, to its (group, index).
    """

    model: IDM
    scales: jax.Array  # (k,) transform scales: a leaf, so new start values do not recompile
    stretch: jax.Array  # (k,) the solver's variable is y / stretch (diagonal preconditioning)
    waveforms: tuple  # per group: the stacked drives
    ts: tuple  # per group: (m, n) sample times from each recording's start [s]
    xs: tuple  # per group: (m, n) measurements [m]
    weights: tuple  # per group: (m, n) weights (1 = fitted, 0 = only simulated)
    specs: tuple = eqx.field(static=True)
    kinds: tuple = eqx.field(static=True)  # per group
    cycles: tuple = eqx.field(static=True)  # per group
    max_steps: tuple = eqx.field(static=True)  # per group
    order: tuple = eqx.field(static=True)  # per recording: (group, index)
    config: SolverConfig = eqx.field(static=True)
    offsets: tuple = eqx.field(static=True)  # per group: a SENSOR_OFFSETS mode
    # per group: ((symbol, value), ...) constants of those runs (a recording's parameters)
    constants: tuple = eqx.field(static=True, default=())

    def to_model(self, y) -> IDM:
        # log-space values are kept within e^+-LOG_BOUND of their scale (no under- or
        # overflow to 0 or inf while a solver explores)
        vals = [
            self.scales[i]
            * (jnp.exp(jnp.clip(y[i], -LOG_BOUND, LOG_BOUND)) if s.transform == "log" else y[i])
            for i, s in enumerate(self.specs)
        ]
        getters = tuple(self.specs)
        return eqx.tree_at(
            lambda m: tuple(s.get(m) for s in getters),
            self.model,
            tuple(jnp.asarray(v, dtype=float) for v in vals),
        )

    def predict_groups(self, y) -> tuple:
        """The sensor reading of every group, (m, n) each."""
        m0 = self.to_model(y)
        out = []
        constants = self.constants or ((),) * len(self.kinds)
        for kind, w, cyc, ts, ms, const in zip(
            self.kinds, self.waveforms, self.cycles, self.ts, self.max_steps, constants
        ):
            m = IDM(m0.params.replace(**dict(const)), m0.effects) if const else m0

            def one(w_, ts_, m=m, kind=kind, cyc=cyc, ms=ms):
                return solve_kind(kind, m, w_, cyc, ts_, self.config, ms).x

            out.append(jax.vmap(one)(w, ts))
        return tuple(out)

    def per_recording(self, groups) -> tuple:
        """Split per-group (m, n) arrays into one array per recording (caller's order)."""
        return tuple(groups[g][j] for g, j in self.order)

    def predict(self, y) -> tuple:
        return self.per_recording(self.predict_groups(y))

    def residuals(self, y):
        """Weighted residuals [um] of every recording, stacked in the caller's order
        (with the sensor's offset, where a recording leaves it unknown, projected out)."""
        res = []
        for pred, x, wt, ts, mode in zip(
            self.predict_groups(y), self.xs, self.weights, self.ts, self.offsets
        ):
            ok = jnp.isfinite(pred)
            r = wt * jnp.where(ok, pred - x, 0.0) / RESIDUAL_SCALE
            if mode != "none":
                r = project_offset(r, wt, ts, mode)
            # a failed solve stays visible (the projection must not take up its flag)
            res.append(jnp.where(ok, r, wt * FAILED_PREDICTION / RESIDUAL_SCALE))
        return jnp.concatenate(self.per_recording(res))

    @property
    def data(self) -> tuple:
        """The measurements, one array per recording."""
        return self.per_recording(self.xs)

    @property
    def sample_weights(self) -> tuple:
        return self.per_recording(self.weights)

    @property
    def n_data(self) -> int:
        return int(sum(x.shape[-1] * x.shape[-2] for x in self.xs))

    @property
    def n_fitted(self) -> int:
        return int(sum(int(np.sum(np.asarray(w) > 0)) for w in self.weights))

    @property
    def recording_kinds(self) -> tuple:
        return tuple(self.kinds[g] for g, _ in self.order)


class Subspace(AbstractProblem):
    r"""`inner` restricted to the rows of `directions` through `origin`:
    $r(z) = r_{inner}(y_0 + E^\top z)$, with $E$ (m, N) the directions (zero rows pad
    a problem to a shared shape: their Jacobian columns are zero, their steps zero)."""

    inner: AbstractProblem
    origin: jax.Array  # (N,)
    directions: jax.Array  # (m, N)
    stretch: jax.Array  # (m,)

    def point(self, z):
        """The inner problem's variable at `z`."""
        return self.origin + z @ self.directions

    def residuals(self, z):
        return self.inner.residuals(self.point(z))

    @property
    def n_data(self) -> int:
        return self.inner.n_data

    @property
    def n_fitted(self) -> int:
        return self.inner.n_fitted


def residual(y, problem: AbstractProblem):
    """The residual handed to optimistix, ``fn(y, args)`` with args = the problem."""
    arrays, static = eqx.partition(problem, eqx.is_array)

    # The data enter as a primal argument whose tangent is ignored: the residual is
    # differentiated with respect to y only.
    @jax.custom_jvp
    def f(y, arrays):
        return eqx.combine(arrays, static).residuals(y)

    @f.defjvp
    def f_jvp(primals, tangents):
        y_, arr_ = primals
        t_, _ = tangents
        r, J = value_and_jacobian(eqx.combine(arr_, static).residuals, y_)
        return r, J @ t_

    return f(y, arrays)


def value_and_jacobian(fn, y):
    """``(fn(y), d fn / dy)`` in one forward-mode pass."""
    J, r = jax.jacfwd(lambda yy: (lambda v: (v, v))(fn(yy)), has_aux=True)(y)
    return r, J


def check_recordings(recordings) -> list[Recording]:
    if isinstance(recordings, Recording):
        recordings = [recordings]
    recordings = list(recordings)
    if not recordings:
        raise FitError("no recordings to fit: pass a list of idm_jax.io.Recording")
    for r in recordings:
        if not isinstance(r, Recording):
            raise FitError(f"expected idm_jax.io.Recording, got {type(r).__name__}")
        if r.experiment == "spring_slider":
            raise FitError(
                f"{r.name}: a spring_slider recording is not an IDM run; fit it with "
                f"idm_jax.slider.fit_friction (or `idm diagnose` on its case)"
            )
        if r.experiment not in EXPERIMENTS:
            raise FitError(f"{r.name}: unknown experiment {r.experiment!r}; use {EXPERIMENTS}")
        if not np.all(np.isfinite(r.x)):
            raise FitError(f"{r.name}: x holds NaN or inf; clean the recording first")
    names = [r.name for r in recordings]
    if len(set(names)) != len(names):
        raise FitError(f"recording names must be unique (they key the results): {names}")
    return recordings


def build_problem(model, recordings, free, config=None, *, drive="auto", weights=None):
    """``(problem, y0, recordings, specs)`` of a fit of `free` to `recordings`.

    `drive` chooses how each recording's command reaches the PE
    (:meth:`idm_jax.io.Recording.waveform`); `weights` optionally maps a recording's
    name to per-sample weights (0 = simulated but not fitted: a validation window).
    """
    idm = as_idm(model)
    recordings = check_recordings(recordings)
    specs = make_specs(idm, free)
    cfg = FIT_SOLVER if config is None else config
    if not isinstance(cfg, SolverConfig):
        raise FitError(f"config must be a SolverConfig, got {type(cfg).__name__}")
    if drive not in DRIVE_SOURCES:
        raise FitError(f"drive must be one of {DRIVE_SOURCES}, got {drive!r}")
    weights = {} if weights is None else dict(weights)
    per = []
    for r in recordings:
        w = r.waveform(drive)
        c = int(r.cycles(drive))
        wt = r.fit_weights() if r.name not in weights else np.asarray(weights[r.name], float)
        if wt.shape != (len(r),):
            raise FitError(f"weights of {r.name}: expected {len(r)} values, got {wt.shape}")
        arrays, static = eqx.partition(w, eqx.is_array)
        kind = recording_kind(r, idm.params)
        key = (
            kind,
            r.sensor_offset,
            len(r),
            c,
            jax.tree.structure(arrays),
            static,
            tuple(np.shape(a) for a in jax.tree.leaves(arrays)),
            tuple(sorted(r.parameters.items())),
        )
        per.append((key, w, c, r, wt))
    groups: dict = {}
    order = []
    for key, w, c, r, wt in per:
        g = groups.setdefault(key, [])
        order.append((list(groups).index(key), len(g)))
        g.append((w, c, r, wt))
    ws, ts, xs, wts, cyc, ms, kinds, offs, consts = [], [], [], [], [], [], [], [], []
    for key, members in groups.items():
        stacked_w = jax.tree.map(
            lambda *a: jnp.stack([jnp.asarray(v) for v in a]), *[m[0] for m in members]
        )
        ws.append(stacked_w)
        ts.append(jnp.stack([jnp.asarray(m[2].t - m[2].t[0], dtype=float) for m in members]))
        xs.append(jnp.stack([jnp.asarray(m[2].x, dtype=float) for m in members]))
        wts.append(jnp.stack([jnp.asarray(m[3]) for m in members]))
        cyc.append(key[3])
        ms.append(max(step_budget(m[0], key[3], cfg) for m in members))
        kinds.append(key[0])
        offs.append(key[1])
        consts.append(key[-1])
    # exact exponents (p of the drives, n unless fitted) compiled into the solves
    cfg = with_folds(cfg, idm, [p[1] for p in per], exclude=tuple(sp.name for sp in specs))
    structural = tuple(dataclasses.replace(sp, scale=1.0) for sp in specs)
    problem = Problem(
        model=idm,
        scales=jnp.asarray([sp.scale for sp in specs], dtype=float),
        stretch=jnp.ones(len(specs)),
        waveforms=tuple(ws),
        ts=tuple(ts),
        xs=tuple(xs),
        weights=tuple(wts),
        specs=structural,
        kinds=tuple(kinds),
        cycles=tuple(cyc),
        max_steps=tuple(ms),
        order=tuple(order),
        config=cfg,
        offsets=tuple(offs),
        constants=tuple(consts) if any(consts) else (),
    )
    y0 = jnp.asarray([sp.to_y(sp.get(idm)) for sp in specs], dtype=float)
    return problem, y0, recordings, specs


@dataclasses.dataclass
class ResidualInfo:
    """What :func:`residual_function` hands back beside the residual."""

    names: tuple[str, ...]
    problem: Problem
    specs: tuple[Spec, ...]
    template: Any

    def to_model(self, y):
        """The model (same type as the input) at transformed vector `y`."""
        return from_idm(self.problem.to_model(jnp.asarray(y)), self.template)

    def to_values(self, y) -> dict[str, float]:
        return {s.name: float(s.from_y(y[i])) for i, s in enumerate(self.specs)}

    def to_y(self, values: dict[str, float]):
        return jnp.asarray([s.to_y(float(values[s.name])) for s in self.specs])

    @property
    def args(self):
        return self.problem


def residual_function(model, recordings, free, *, config=None, drive="auto"):
    """The residual of a fit, for use with any optimistix least-squares solver.

    **Returns:** ``(fn, y0, info)``: ``fn(y, args) -> residuals`` (scaled by
    :data:`RESIDUAL_SCALE`, i.e. in micrometres), called with ``args = info.args``;
    `y0` the transformed start vector; `info` with ``to_model(y)``, ``to_values(y)``,
    ``to_y(values)`` and `names`.
    """
    problem, y0, _, specs = build_problem(model, recordings, free, config, drive=drive)
    info = ResidualInfo(
        names=tuple(s.name for s in specs), problem=problem, specs=specs, template=model
    )
    return residual, y0, info


def predict(model: IDM, recordings, config=None) -> list[np.ndarray] | None:
    """The model's sensor reading at every recording's samples (None if a solve fails),
    solved with `config` (default: :func:`idm_jax.simulate`'s)."""
    out = []
    kw = {} if config is None else {"config": config}
    for rec in recordings:
        ts = rec.t - rec.t[0]
        w, cyc = rec.waveform(), rec.cycles()
        rig, solve, _ = _FORMS[recording_kind(rec, model.params)]
        try:
            tr = solve(
                rig(model.params.replace(**rec.parameters), model.effects), w, cyc, ts=ts, **kw
            )
        except SimulationError:
            return None
        out.append(np.asarray(tr.x))
    return out


def predict_many(models, recordings, config=None) -> list[list[np.ndarray] | None]:
    """:func:`predict` of several models of one structure (the score tests' probes: one
    model with one effect field changed each), as one vmapped solve per recording: the
    lanes share one program and each keeps its own steps. A lane whose solve fails
    (diffrax's result, or a state that is not finite) is None."""
    if not models:
        return []
    m0 = models[0]
    stacked = jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *models)
    config = DEFAULT_SOLVER if config is None else config
    ok = np.ones(len(models), dtype=bool)
    out = []
    for rec in recordings:
        ts = jnp.asarray(rec.t - rec.t[0], dtype=float)
        w, cyc = rec.waveform(), int(rec.cycles())
        kind = recording_kind(rec, m0.params)
        cfg = resolve_adjoint(with_folds(config, m0, w))
        ms = step_budget(w, cyc, cfg)

        def one(m, w=w, cyc=cyc, ts=ts, cfg=cfg, ms=ms, kind=kind, rec=rec):
            m = IDM(m.params.replace(**rec.parameters), m.effects)
            tr = solve_kind(kind, m, w, cyc, ts, cfg, ms)
            return tr.x, getattr(tr.result, "_value", tr.result)  # the rig's scan: a 0

        x, code = eqx.filter_vmap(one)(stacked)
        x, code = np.asarray(x), np.asarray(code)
        ok &= (code == 0) & np.all(np.isfinite(x), axis=1)
        out.append(x)
    return [[x[i] for x in out] if ok[i] else None for i in range(len(models))]
