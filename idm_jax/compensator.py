r"""Feedforward hysteresis compensation (Section 7 of the paper, Fig. 10).

The PE's effective stroke is $d_{33} V - h$, with the Bouc-Wen state $h$ driven by the
voltage path alone (rate independent). The compensator computes the voltage $V$ whose
effective stroke follows the desired drive's hysteresis-free stroke $d_{33} V_d$:

$$d_{33} V - h(V) = d_{33} V_d \quad\Longrightarrow\quad V = V_d + h/d_{33}.$$

Differentiating along the path, with $dh = g(h, \operatorname{sgn} dV)\, dV$ and
$g(h, s) = \alpha d_{33} - \beta s h - \gamma |h|$ (eq. 3),

$$\bigl(1 - g/d_{33}\bigr)\, dV = dV_d, \qquad dh = g\, dV,$$

one ODE for $h$ in the desired drive's phase time (so the ellipse's vertical end is
no harder than elsewhere). The sign of $dV$ must agree with the denominator: if
$1 - g(h, \operatorname{sgn} dV_d)/d_{33} > 0$ the compensated voltage moves with the
desired one (realistic hysteresis, $\alpha < 1$); otherwise, if
$1 - g(h, -\operatorname{sgn} dV_d)/d_{33} < 0$, against it (the paper's literal
$\alpha = 10$, whose effective stroke decreases with V); if neither, the inverse does
not exist there and the voltage is held (counted in ``non_invertible_fraction``).

Voltages beyond the amplifier's range are clipped (with a warning); while clipped, V
is constant, so $h$ is too, and the compensation resumes when $V_d + h/d_{33}$
re-enters the range. The result, :class:`Compensated`, is a phase-time waveform:
$h(\tau)$ is stored at knots and interpolated by cubic Hermite polynomials with the
exact one-sided slopes, so the voltage is $C^1$ between the desired drive's corners.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._config import require_x64
from ._errors import IDMError
from ._hysteresis import bouc_wen_rate
from ._ode import TSIT5_SOLVER, solve_scaled
from ._params import IDMParams
from .waveforms import V_AMPLIFIER, AbstractWaveform, Drive, Held, WaveformError


class CompensatorClipWarning(IDMError, UserWarning):
    """The compensated voltage left the amplifier's range and was clipped."""


def _tau_span(w, cycles):
    return w.tau_span(cycles)


def _compensated_rates(h, d: Drive, p: IDMParams, v_lo, v_hi):
    """(dh, dV, invertible) for the desired drive step ``d`` at hysteresis state h."""
    d33 = p.d33
    sd = jnp.sign(d.dV)

    def g(s):
        return p.alpha * d33 - p.beta * s * h - p.gamma * jnp.abs(h)

    DA = 1.0 - g(sd) / d33  # dV along dV_d
    DB = 1.0 - g(-sd) / d33  # dV against dV_d
    okA, okB = DA > 0, DB < 0
    safeA = jnp.where(okA, DA, 1.0)
    safeB = jnp.where(okB, DB, -1.0)
    dV = jnp.where(okA, d.dV / safeA, jnp.where(okB, d.dV / safeB, 0.0))
    V_raw = d.V + h / d33
    clipped = (V_raw >= v_hi) | (V_raw <= v_lo)
    dV = jnp.where(clipped, 0.0, dV)
    dh = bouc_wen_rate(h, dV, p.alpha, p.beta, p.gamma, d33)
    invertible = okA | okB | (d.dV == 0)
    return dh, dV, invertible, clipped


class Compensated(AbstractWaveform):
    r"""The compensated drive $V = \mathrm{clip}(V_d + h/d_{33})$ in the desired drive's
    phase time (see the module docstring). Beyond the computed `cycles` the last cycle
    is repeated."""

    desired: AbstractWaveform
    knots: Float[Array, " n"]
    h: Float[Array, " n"]
    slope_right: Float[Array, " n-1"]  # dh/dtau at each interval's left end
    slope_left: Float[Array, " n-1"]  # dh/dtau at each interval's right end
    d33: Float[Array, ""]
    cycles: int = eqx.field(static=True)
    v_lo: float = eqx.field(static=True, default=-V_AMPLIFIER)
    v_hi: float = eqx.field(static=True, default=V_AMPLIFIER)
    diagnostics: tuple = eqx.field(static=True, default=())

    @property
    def period(self):
        return self.desired.period

    def duration(self, cycles):
        return self.desired.duration(cycles)

    def tau_span(self, cycles):
        return _tau_span(self.desired, cycles)

    def corners(self, cycles):
        return self.desired.corners(cycles)

    def corner_pattern(self):
        return self.desired.corner_pattern()

    def tau_of_t(self, t):
        return self.desired.tau_of_t(t)

    def hysteresis(self, tau):
        """(h, dh/dtau): the compensator's predicted Bouc-Wen state at phase time tau."""
        P = _tau_span(self.desired, 1)
        tau = jnp.asarray(tau, dtype=float)
        # beyond the computed span, repeat its last period (the span's end stays put)
        extra = jnp.ceil((tau - self.cycles * P) / P)
        tl = tau - jnp.maximum(extra, 0.0) * P
        n = self.knots.shape[0]
        i = jnp.clip(jnp.searchsorted(self.knots, tl, side="right") - 1, 0, n - 2)
        t0, t1 = self.knots[i], self.knots[i + 1]
        L = t1 - t0
        s = jnp.clip((tl - t0) / L, 0.0, 1.0)
        h0, h1 = self.h[i], self.h[i + 1]
        m0, m1 = self.slope_right[i] * L, self.slope_left[i] * L
        s2, s3 = s * s, s * s * s
        h = (
            (2 * s3 - 3 * s2 + 1) * h0
            + (s3 - 2 * s2 + s) * m0
            + (-2 * s3 + 3 * s2) * h1
            + (s3 - s2) * m1
        )
        dh = (
            (6 * s2 - 6 * s) * h0
            + (3 * s2 - 4 * s + 1) * m0
            + (-6 * s2 + 6 * s) * h1
            + (3 * s2 - 2 * s) * m1
        ) / L
        return h, dh

    def drive(self, tau):
        d = self.desired.drive(tau)
        h, dh = self.hysteresis(tau)
        V_raw = d.V + h / self.d33
        V = jnp.clip(V_raw, self.v_lo, self.v_hi)
        inside = (V_raw > self.v_lo) & (V_raw < self.v_hi)
        dV = jnp.where(inside, d.dV + dh / self.d33, 0.0)
        return Drive(d.t, d.dt, V, dV)


def _knots(desired: AbstractWaveform, cycles: int, n_per_cycle: int) -> np.ndarray:
    span = float(_tau_span(desired, cycles))
    base = np.linspace(0.0, span, cycles * n_per_cycle + 1)
    corners = np.asarray(desired.corners(cycles), dtype=float)
    k = np.unique(np.concatenate([base, corners[(corners >= 0) & (corners <= span)]]))
    # drop knots closer than 1e-9 of an interval (a corner next to a grid point)
    keep = np.concatenate([[True], np.diff(k) > 1e-9 * span / (cycles * n_per_cycle)])
    return k[keep]


@eqx.filter_jit
def _integrate(params, desired, knots, v_lo, v_hi, rtol, max_steps, cycles):
    def rates(tau, h, args):
        dh, *_ = _compensated_rates(h, desired.drive(tau), params, v_lo, v_hi)
        return dh

    # Tsit5 and PIDController(rtol, atol=rtol) (pure integral control) stepping onto the
    # desired drive's corners
    config = dataclasses.replace(TSIT5_SOLVER, rtol=rtol, atol=rtol)
    h, _, result = solve_scaled(
        rates,
        jnp.asarray(0.0),
        1e-6,  # h's scale [m]
        config,
        desired,
        cycles,
        t0=knots[0],
        t1=knots[-1],
        ts=knots,
        max_steps=max_steps,
    )
    L = knots[1:] - knots[:-1]
    eps = 1e-7 * L

    def slope(tau, hk):
        d = desired.drive(tau)
        dh, _, inv, clip = _compensated_rates(hk, d, params, v_lo, v_hi)
        return dh, inv, clip

    sr, inv_r, clip_r = jax.vmap(slope)(knots[:-1] + eps, h[:-1])
    sl, _, _ = jax.vmap(slope)(knots[1:] - eps, h[1:])
    return h, sr, sl, inv_r, clip_r, result


def compensate(
    params: IDMParams | None,
    desired: AbstractWaveform,
    cycles: int = 10,
    *,
    n_per_cycle: int = 600,
    v_limit: float = V_AMPLIFIER,
    rtol: float = 1e-10,
    warn: bool = True,
) -> Compensated:
    r"""The feedforward-compensated drive for `desired` over `cycles` periods.

    **Arguments:** `params` (its Bouc-Wen `alpha`, `beta`, `gamma` and `d33`);
    `desired` any waveform with a ``period``; `cycles` how many periods to compute
    (the hysteresis starts virgin, $h = 0$; later periods repeat the last one);
    `n_per_cycle` interpolation knots per period (in phase time); `v_limit` the
    amplifier range [V] (the output is clipped to $\pm$`v_limit`).

    **Returns:** a :class:`Compensated` waveform, with the diagnostics
    ``compensated.info`` (clipped and non-invertible fractions, voltage range).
    Warns with :class:`CompensatorClipWarning` if the voltage was clipped.
    """
    require_x64()
    params = IDMParams() if params is None else params
    if not isinstance(desired, AbstractWaveform) or isinstance(desired, Held):
        # a held record has no period to repeat
        raise WaveformError("the desired waveform needs a period (a periodic drive)")
    if isinstance(cycles, bool) or not isinstance(cycles, (int, np.integer)) or cycles < 1:
        raise ValueError(f"cycles must be a positive integer, got {cycles!r}")
    if not 0 < v_limit <= V_AMPLIFIER:
        raise ValueError(f"v_limit must be in (0, {V_AMPLIFIER:g}] V, got {v_limit}")
    knots = _knots(desired, int(cycles), int(n_per_cycle))
    max_steps = 20 * knots.size + 10000
    h, sr, sl, inv, clip, result = _integrate(
        params,
        desired,
        jnp.asarray(knots),
        -float(v_limit),
        float(v_limit),
        float(rtol),
        int(max_steps),
        int(cycles),
    )
    if int(np.asarray(result._value)) != 0 or not np.all(np.isfinite(np.asarray(h))):
        raise RuntimeError(
            "the compensator's hysteresis integration failed: check the Bouc-Wen "
            f"parameters (alpha={float(params.alpha)}, beta={float(params.beta)}, "
            f"gamma={float(params.gamma)})"
        )
    L = np.diff(knots)
    w = L / L.sum()
    clip_frac = float(np.sum(w * np.asarray(clip)))
    noninv = float(np.sum(w * ~np.asarray(inv)))
    V_raw = np.asarray(jax.vmap(desired.drive)(jnp.asarray(knots)).V) + np.asarray(h) / float(
        params.d33
    )
    info = {
        "clipped_fraction": clip_frac,
        "non_invertible_fraction": noninv,
        "V_raw_min": float(V_raw.min()),
        "V_raw_max": float(V_raw.max()),
        "v_limit": float(v_limit),
    }
    comp = Compensated(
        desired=desired,
        knots=jnp.asarray(knots),
        h=h,
        slope_right=sr,
        slope_left=sl,
        d33=params.d33,
        cycles=int(cycles),
        v_lo=-float(v_limit),
        v_hi=float(v_limit),
        diagnostics=tuple(info.items()),
    )
    if warn and clip_frac > 0:
        warnings.warn(
            f"the compensated voltage needs {V_raw.min():.1f}..{V_raw.max():.1f} V, beyond "
            f"the amplifier's +-{v_limit:g} V: clipped over {100 * clip_frac:.2f} % of the "
            "drive's phase time (lower the amplitude or expect residual hysteresis)",
            CompensatorClipWarning,
            stacklevel=2,
        )
    if warn and noninv > 0:
        warnings.warn(
            f"the Bouc-Wen model is not invertible over {100 * noninv:.2f} % of the drive "
            "(the effective stroke's slope changes sign there): the voltage is held",
            CompensatorClipWarning,
            stacklevel=2,
        )
    return comp


def info(comp: Compensated) -> dict:
    """The diagnostics of :func:`compensate` (clipped / non-invertible fractions, V range)."""
    return dict(comp.diagnostics)


def effective_stroke(
    params: IDMParams, waveform: AbstractWaveform, cycles: int = 1, n_per_cycle: int = 2000
):
    r"""Integrate the PE's Bouc-Wen state along `waveform`; return
    ``(t, V, d33 V - h)`` sampled uniformly in phase time (the rig's own solver,
    :func:`idm_jax.simulate_fixed_body`, with the main body held)."""
    from ._simulate import simulate_fixed_body

    span = float(_tau_span(waveform, cycles))
    taus = np.linspace(0.0, span, cycles * n_per_cycle + 1)
    ts = np.asarray(jax.vmap(waveform.drive)(jnp.asarray(taus)).t)
    ts = np.maximum.accumulate(ts)
    ts = np.unique(ts)
    tr = simulate_fixed_body(params, waveform, cycles, ts=ts)
    stroke = float(params.d33) * np.asarray(tr.V) - np.asarray(tr.h)
    return np.asarray(tr.t), np.asarray(tr.V), stroke


# ----------------------------------------------------------------------------------
# Fig. 10 and the numbers for `idm reproduce`
# ----------------------------------------------------------------------------------


def _loss(step_with, step_0):
    return 100.0 * (step_0 - step_with) / step_0 if step_0 != 0 else math.nan


def reproduction_entry(
    params: IDMParams, out_dir, cycles: int = 10, skip: int | None = None, n_per_cycle: int = 300
) -> dict:
    """Section 7 with the given Bouc-Wen parameters: Fig. 10 and the loss numbers.

    Forward ellipse (paper's settings, 100 V). Step per cycle is the mean advance over
    the cycles after `skip` (default: the last half, as in :mod:`idm_jax.reproduce`).
    Writes ``fig10_compensator.png`` into `out_dir`; returns
    ``compensated_displacement_loss_percent``, ``displacement_loss_percent`` and the
    steps, the voltage range and the clipped fraction.
    """
    from . import waveforms
    from ._simulate import simulate
    from .design import step_per_cycle

    params = IDMParams() if params is None else params
    skip = cycles - max(1, cycles // 2) if skip is None else skip
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    desired = waveforms.ellipse("forward")
    free = params.replace(alpha=0.0, beta=0.0, gamma=0.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", CompensatorClipWarning)
        comp = compensate(params, desired, cycles)
    s0 = step_per_cycle(free, desired, cycles, skip)["step_per_cycle"]
    sh = step_per_cycle(params, desired, cycles, skip)["step_per_cycle"]
    sc = step_per_cycle(params, comp, cycles, skip)["step_per_cycle"]
    # Effective stroke error of the compensated drive over the last computed cycle.
    t, V, stroke = effective_stroke(params, comp, cycles=min(cycles, 2), n_per_cycle=1000)
    want = float(params.d33) * np.asarray(desired.voltage(t))
    stroke_err = float(np.max(np.abs(stroke - want)) / (float(params.d33) * 100.0))
    ci = info(comp)
    out = {
        "compensated_displacement_loss_percent": round(_loss(sc, s0), 5),
        "displacement_loss_percent": round(_loss(sh, s0), 5),
        "compensator_step_per_cycle_um": {
            "no_hysteresis": s0 * 1e6,
            "hysteresis": sh * 1e6,
            "compensated": sc * 1e6,
        },
        "compensator_voltage_range_V": [ci["V_raw_min"], ci["V_raw_max"]],
        "compensator_clipped_fraction": ci["clipped_fraction"],
        "compensator_non_invertible_fraction": ci["non_invertible_fraction"],
        "compensator_stroke_error_percent": 100 * stroke_err,
        "compensator_bouc_wen": {k: float(getattr(params, k)) for k in ("alpha", "beta", "gamma")},
        "compensator_warnings": [str(w.message) for w in caught],
        "compensator_step_definition": f"mean x1 advance per period over cycles {skip}..{cycles}",
    }
    from matplotlib.figure import Figure

    trs = {
        "with compensator": simulate(params, comp, cycles, n_per_cycle=n_per_cycle),
        "without hysteresis": simulate(free, desired, cycles, n_per_cycle=n_per_cycle),
        "with hysteresis": simulate(params, desired, cycles, n_per_cycle=n_per_cycle),
    }
    fig = Figure(figsize=(10, 3.8), layout="tight")
    ax0, ax1 = fig.subplots(1, 2)
    styles = {"with compensator": "-", "without hysteresis": ":", "with hysteresis": "--"}
    for lab, tr in trs.items():
        ax1.plot(np.asarray(tr.t) * 1e3, np.asarray(tr.x1) * 1e6, styles[lab], label=lab)
    ax1.set_xlabel("t [ms]")
    ax1.set_ylabel("x1 [um]")
    ax1.set_title(
        f"Fig. 10b: loss {out['displacement_loss_percent']:.2f} % -> "
        f"{out['compensated_displacement_loss_percent']:.3f} %"
    )
    ax1.legend()
    tt = np.linspace(0, 2 * float(desired.T), 2000)
    ax0.plot(tt * 1e3, np.asarray(desired.voltage(tt)), ":", label="desired V_d")
    ax0.plot(tt * 1e3, np.asarray(comp.voltage(tt)), "-", label="compensated V")
    ax0.set_xlabel("t [ms]")
    ax0.set_ylabel("V [V]")
    ax0.set_title("Fig. 10a: the feedforward (inverse Bouc-Wen) drive")
    ax0.legend()
    fig.savefig(Path(out_dir) / "fig10_compensator.png", dpi=120)
    out["compensator_figure"] = "fig10_compensator.png"
    return out


__all__ = [
    "Compensated",
    "CompensatorClipWarning",
    "compensate",
    "effective_stroke",
    "info",
    "reproduction_entry",
]
