r"""Real fixed-body recordings: the paper's rig model, a learned stroke term, validated
on the rest of the record.

The identification rig (eq. 6 of docs/model.md),
$m_p\ddot x_p + c_p\dot x_p + k_p x_p = k_p(d_{33}V - h)$, driven at 1 Hz is
quasi-static: $m_p\omega^2/k_p \approx 10^{-9}$ and $c_p\omega/k_p \approx 10^{-6}$, so
$x_p = d_{33}V - h$ to within far less than the sensor's resolution. The real records
are therefore fitted with

$$\hat x_k = x_0 + d_{33}V_k - h_k + S_k,\qquad S_k = s\,f_w(u_k),$$

$h$ the Bouc-Wen state integrated along the sampled voltage (midpoint rule in $V$, with
the core's :func:`idm_jax.bouc_wen_rate`), $x_0$ the sensor offset, and $f_w$ an MLP of
$u = (V, \dot V, h, \bar V)$ — voltage, its rate, the hysteresis state, and a slow
memory $\bar V$ (the voltage low-passed over one drive period: what creep would follow).
In the rig a stroke error and a sensor error are the same term; its part along
$1$ and $V$ over the fit window is removed ($x_0$ and $d_{33}$ carry it), so the term
holds only what the paper's rig cannot. Fitted by the fitting layer's
Levenberg-Marquardt (:func:`idm_jax.fit._solve.solve_along`) on the fit window of each
record; the whole record is simulated, and the error is reported on the fit window and
on the validation window separately.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from .._hysteresis import bouc_wen_rate
from ..fit._problem import AbstractProblem
from ..fit._solve import solve_along
from ._describe import sensitivity, stlsq

RIG_INPUTS = ("V", "dVdt", "h", "V_slow")
RIG_KIND = {"V": "voltage", "dVdt": "voltage_rate", "h": "hysteresis", "V_slow": "creep"}
OUT = 1e-7  # [m] output scale of the learned stroke
#: Step limit of the Bouc-Wen rig fit before the learned term: its Levenberg-Marquardt
#: follows the d33-alpha valley (d33 (1 - alpha) sets the slope) for ~100 steps on a
#: real record; a step costs milliseconds.
BASELINE_STEPS = 200


def _lowpass(t, V, tau):
    out = np.empty_like(V)
    out[0] = V[0]
    for i in range(1, V.size):
        a = 1.0 - math.exp(-(t[i] - t[i - 1]) / tau)
        out[i] = out[i - 1] + a * (V[i] - out[i - 1])
    return out


def _period(t, V):
    from ..io import Recording

    return Recording(t=t, V=V, x=np.zeros_like(V)).period()


class RigTerm(eqx.Module):
    r"""The learned stroke of the rig [m]: an MLP of (V, dV/dt, h, V_slow), normalised,
    less its part along 1 and V over the fit window, ``linear = (a, b)``:
    $S(u) = 10^{-7}\,\mathrm{mlp}(\hat u) - a - b\hat V$."""

    weights: eqx.nn.MLP
    structure: eqx.nn.MLP = eqx.field(static=True)
    center: tuple = eqx.field(static=True)
    spread: tuple = eqx.field(static=True)
    linear: jax.Array = eqx.field(default_factory=lambda: jnp.zeros(2))
    input_names = RIG_INPUTS
    placement = "stroke"

    def raw(self, u):
        """The MLP's stroke [m], before its 1 and V part is removed."""
        mlp = eqx.combine(self.weights, self.structure)
        return OUT * mlp((u - jnp.asarray(self.center)) / jnp.asarray(self.spread))

    def value(self, u):
        v_hat = (u[0] - self.center[0]) / self.spread[0]
        return self.raw(u) - self.linear[0] - self.linear[1] * v_hat

    def with_weights(self, weights, U, mask) -> RigTerm:
        """This term with `weights`, its 1 and V part refitted on the rows `mask` of
        the inputs `U` (n, 4)."""
        term = eqx.tree_at(lambda m: m.weights, self, weights)
        S = jax.vmap(term.raw)(U)
        A = jnp.stack([jnp.ones_like(S), (U[:, 0] - self.center[0]) / self.spread[0]], 1)
        A = A * mask[:, None]
        linear = jnp.linalg.solve(A.T @ A, A.T @ (S * mask))
        return eqx.tree_at(lambda m: m.linear, term, linear)


def _h_path(V, p):
    """Bouc-Wen h along the sampled voltage (midpoint rule per sample)."""
    d33, alpha, beta, gamma = p

    def step(h, dV):
        k1 = bouc_wen_rate(h, dV, alpha, beta, gamma, d33)
        k2 = bouc_wen_rate(h + 0.5 * k1, dV, alpha, beta, gamma, d33)
        hn = h + k2
        return hn, hn

    _, hs = jax.lax.scan(step, jnp.zeros(()), jnp.diff(V))
    return jnp.concatenate([jnp.zeros(1), hs])


class _RigProblem(AbstractProblem):
    r"""The rig's residual [um] on the fit window (zero outside it), then the ridge
    penalty $\sqrt\lambda\,w$ of the learned term's weights. The variable:
    ``(x0 [um], log|d33|, alpha, beta*Vs, gamma*Vs, weights...)``."""

    V: jax.Array
    rate: jax.Array
    slow: jax.Array
    x: jax.Array
    mask: jax.Array
    lam: jax.Array
    term: RigTerm | None
    unravel: Callable | None = eqx.field(static=True)
    k: int = eqx.field(static=True)
    v_scale: float = eqx.field(static=True)
    sign: float = eqx.field(static=True)
    size: int = eqx.field(static=True)  # the residual's length
    stretch: jax.Array

    @property
    def n_data(self) -> int:
        return self.size

    def physical(self, q):
        """(d33 [m/V], alpha, beta [1/V], gamma [1/V])."""
        return (self.sign * jnp.exp(q[1]), q[2], q[3] / self.v_scale, q[4] / self.v_scale)

    def predict(self, q):
        """Predicted x [m], the Bouc-Wen h [m] and the learned term (or None)."""
        p = self.physical(q)
        h = _h_path(self.V, p)
        xh = q[0] * 1e-6 + p[0] * self.V - h
        if self.term is None or self.unravel is None:
            return xh, h, None
        U = jnp.stack([self.V, self.rate, h, self.slow], axis=1)
        term = self.term.with_weights(self.unravel(q[self.k :]), U, self.mask)
        return xh + jax.vmap(term.value)(U), h, term

    def residuals(self, q):
        xh, _, _ = self.predict(q)
        r = self.mask * (xh - self.x) / 1e-6
        return jnp.concatenate([r, jnp.sqrt(self.lam) * q[self.k :]])


@dataclasses.dataclass
class RigFit:
    """A fitted rig model (see the module docstring); errors in metres."""

    phys: dict
    rmse_fit: float
    rmse_validate: float
    n_params: int
    term: RigTerm | None
    prediction: np.ndarray


def _prepare(rec):
    t = np.asarray(rec.t - rec.t[0], dtype=float)
    V = np.asarray(rec.V, dtype=float)
    T = _period(t, V)
    rate = np.gradient(V, t)
    rscale = float(np.std(rate)) or 1.0
    slow = _lowpass(t, V, T)
    return t, V, rate / np.sqrt(rscale**2 + rate**2), slow, T


def fit_rig(
    rec,
    fit_window,
    *,
    validate_window=None,
    learned: bool = False,
    width: int = 16,
    lam_rel=1e-3,
    noise=None,
    start=None,
    seed=0,
    max_steps=40,
):
    """Fit the rig model (with the learned stroke if `learned`) on `fit_window`
    (t0, t1) [s] of `rec`, at most `max_steps` Levenberg-Marquardt steps; the rest of
    the record is the validation window."""
    t, V, rate, slow, T = _prepare(rec)
    x = np.asarray(rec.x, dtype=float)
    fit_m = (t >= fit_window[0]) & (t < fit_window[1])
    Vs = float(np.ptp(V)) or 1.0
    # physical parameters: x0 [um], log d33, alpha, beta*Vs, gamma*Vs
    d33_0 = float(np.polyfit(V[fit_m], x[fit_m], 1)[0]) or 1e-7
    sgn = 1.0 if d33_0 > 0 else -1.0
    p0 = (
        np.array(
            [
                float(np.mean(x[fit_m])) * 1e6 - d33_0 * np.mean(V[fit_m]) * 1e6,
                math.log(abs(d33_0)),
                0.3,
                1.0,
                0.0,
            ]
        )
        if start is None
        else start
    )
    term = None
    if learned:
        mlp = eqx.nn.MLP(4, "scalar", width, 1, activation=jnp.tanh, key=jax.random.PRNGKey(seed))
        mlp = eqx.tree_at(
            lambda m: (m.layers[-1].weight, m.layers[-1].bias),
            mlp,
            (jnp.zeros_like(mlp.layers[-1].weight), jnp.zeros_like(mlp.layers[-1].bias)),
        )
        w, s = eqx.partition(mlp, eqx.is_array)
        # h is normalised by the stroke scale (its spread is not known before the fit)
        hs = 0.15 * abs(d33_0) * Vs
        center = (float(np.mean(V)), 0.0, 0.0, float(np.mean(slow)))
        spread = (
            float(np.std(V)) or 1.0,
            float(np.std(rate)) or 1.0,
            hs,
            float(np.std(slow)) or 1.0,
        )
        term = RigTerm(weights=w, structure=s, center=center, spread=spread)
        w0, unravel = ravel_pytree(term.weights)
    else:
        w0, unravel = jnp.zeros(0), None
    sig = noise if noise is not None else 1e-8
    lam = lam_rel * int(fit_m.sum()) * (sig / 1e-6) ** 2
    problem = _RigProblem(
        V=jnp.asarray(V),
        rate=jnp.asarray(rate),
        slow=jnp.asarray(slow),
        x=jnp.asarray(x),
        mask=jnp.asarray(fit_m, dtype=float),
        lam=jnp.asarray(lam),
        term=term,
        unravel=unravel,
        k=int(p0.size),
        v_scale=Vs,
        sign=sgn,
        size=int(V.size + np.size(w0)),
        stretch=jnp.ones(p0.size + np.size(w0)),
    )
    q0 = jnp.concatenate([jnp.asarray(p0, dtype=float), jnp.asarray(w0)])
    q, _, _, _ = solve_along(
        problem, q0, jnp.eye(q0.size), max_steps=max_steps, scale_rows=int(V.size)
    )
    xh, h, tm = problem.predict(q)
    xh = np.asarray(xh)
    e = xh - x
    if validate_window is None:
        val_m = ~fit_m & (t >= fit_window[1])
    else:
        val_m = (t >= validate_window[0]) & (t < validate_window[1])
    p = problem.physical(q)
    phys = {
        "x0": float(q[0]) * 1e-6,
        "d33": float(p[0]),
        "alpha": float(p[1]),
        "beta": float(p[2]),
        "gamma": float(p[3]),
    }
    out = RigFit(
        phys=phys,
        rmse_fit=float(np.sqrt(np.mean(e[fit_m] ** 2))),
        rmse_validate=float(np.sqrt(np.mean(e[val_m] ** 2))) if val_m.any() else math.nan,
        n_params=int(q.size) - (2 if tm is not None else 0),
        term=tm,
        prediction=xh,
    )
    return out, (t, V, rate, slow, np.asarray(h), x)


def describe_rig(fit: RigFit, data) -> dict:
    """Which inputs the learned stroke follows, its asymmetry, and a sparse formula."""
    t, V, rate, slow, h, x = data
    term = fit.term
    U = np.stack([V, rate, h, slow])
    S = np.asarray(jax.vmap(term.value)(jnp.asarray(U.T)))
    sens = sensitivity(term, U)
    # point symmetry of a Bouc-Wen loop: (V, dV, h) -> (2Vc - V, -dV, 2hc - h)
    Vc, hc, sc = float(np.mean(V)), float(np.mean(h)), float(np.mean(slow))
    Ur = np.stack([2 * Vc - V, -rate, 2 * hc - h, 2 * sc - slow])
    Sr = np.asarray(jax.vmap(term.value)(jnp.asarray(Ur.T)))
    even = 0.5 * (S + Sr)  # the part a point-symmetric loop cannot have
    asym = float(np.var(even) / max(np.var(S), 1e-300))
    Vn = (V - Vc) / (np.std(V) or 1.0)
    cols = {
        "1": np.ones_like(V),
        "V": Vn,
        "V^2": Vn**2,
        "V^3": Vn**3,
        "h": h,
        "dV/dt": rate,
        "sign(dV/dt)": np.tanh(rate / 0.05),
        "V_slow": slow - sc,
        "|V|*sign(dV/dt)": np.abs(Vn) * np.tanh(rate / 0.05),
    }
    coefs, r2 = stlsq(cols, S)
    kinds = {
        "V": "voltage",
        "V^2": "asymmetry",
        "V^3": "voltage",
        "h": "hysteresis",
        "dV/dt": "rate_dependence",
        "sign(dV/dt)": "hysteresis_shape",
        "|V|*sign(dV/dt)": "hysteresis_shape",
        "V_slow": "creep",
    }
    contrib = {}
    for n, c in coefs.items():
        if n != "1":
            contrib[kinds[n]] = contrib.get(kinds[n], 0.0) + float(np.var(c * cols[n]))
    top = max(sens, key=sens.get)
    return {
        "placement": "stroke",
        "inputs": {n: round(v, 4) for n, v in sens.items()},
        "amplitude": float(np.sqrt(np.mean(S**2))),
        "peak": float(np.max(np.abs(S))),
        "units": "m",
        "asymmetry_share": asym,
        "main_argument": top,
        "dependence": max(contrib, key=contrib.get) if contrib and r2 > 0.5 else RIG_KIND[top],
        "expression": " + ".join(f"{c:.3g}*{n}" for n, c in coefs.items())
        + "  [m]"
        + " (V normalised: (V - Vc)/std V)",
        "symbolic_r2": float(r2),
        "rmse_train": fit.rmse_fit,
        "rmse_heldout": fit.rmse_validate,
    }


def close_gap_rig(rec, fit_window, *, validate_window=None, noise=None, **kw) -> dict:
    """Bouc-Wen rig fit, then with the learned stroke; both validated on the rest of the
    record (or on `validate_window`)."""
    from ..fit._stats import noise_floor

    base, data = fit_rig(rec, fit_window, validate_window=validate_window, max_steps=BASELINE_STEPS)
    fit_m = (data[0] >= fit_window[0]) & (data[0] < fit_window[1])
    if noise is None:
        noise = noise_floor([(base.prediction - data[-1])[fit_m]])
    start = np.array(
        [
            base.phys["x0"] * 1e6,
            math.log(abs(base.phys["d33"])),
            base.phys["alpha"],
            base.phys["beta"] * float(np.ptp(data[1])),
            base.phys["gamma"] * float(np.ptp(data[1])),
        ]
    )
    nn, data = fit_rig(
        rec,
        fit_window,
        validate_window=validate_window,
        learned=True,
        noise=noise,
        start=start,
        **kw,
    )
    learned = describe_rig(nn, data)
    learned.update(
        {
            "baseline_rmse_train": base.rmse_fit,
            "baseline_rmse_heldout": base.rmse_validate,
            "noise_floor": float(noise),
            "baseline_params": base.phys,
            "params": nn.phys,
        }
    )
    return {"learned": learned, "baseline": base, "fit": nn, "data": data}
