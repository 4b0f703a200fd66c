r"""The paper's adaptive identification of the Bouc-Wen parameters (Section 5, eqs. 6-9).

On a fixed-body recording (main body screwed down, `x` = the PE end $x_p$):

1. **Recover h from x_p (eq. 6).** $h = d_{33} V - x_p - (m_p \ddot x_p + c_p \dot x_p)/k_p$.
   The derivatives of the noisy, 10 nm-quantised signal come from a **Savitzky-Golay
   filter**: a least-squares polynomial of degree `polyorder` (default 4) over a
   sliding window of `window` samples, differentiated analytically; $x_p$ itself is
   taken from the same fit. The default window is a quarter period of the rig's PE
   mode, $\frac{\pi}{2}\sqrt{m_p/k_p}$ = 35 us with Table 1. It cannot be longer:
   every corner of the drive makes the lightly damped (2 %) 7.1 kHz mode ring, and
   the inertial term $m_p\ddot x_p/k_p$ is then as large as the ringing itself
   (~0.2-0.5 um for a 0.5 ms, 100 V rise), so a window that smooths the ringing
   puts that error straight into h. Measured consequence (notebook 02, and
   ``tests/test_adaptive.py``): the recovered h is good to ~1 % of its size, which
   pins alpha and beta but biases the weakly excited gamma by tens of percent
   unless the record is sampled fast (>= 300 kHz) and the drive has slow corners
   (the triangle, not the ellipse, whose infinite end slope is an impulse to the
   mode). Output-error least squares (:func:`idm_jax.fit.fit`) needs no derivatives
   and does not have this problem.
2. **Estimator and projection law (eqs. 7-9),** run as one jitted `lax.scan`:
   $\hat h(k) = h(k-1) + \phi(k-1)^T\hat\theta(k-1)$, $e(k) = \hat h(k) - h(k)$,
   $\mu(k) = \theta(k-1) - \gamma_0 e(k)\phi(k-1)/(\beta_0 + |\phi(k-1)|^2)$, and
   $\theta(k) = \mu(k)$ if $|\mu(k)| \le M_\theta$, else $M_\theta\,\mu(k)/|\mu(k)|$.

**The regressor scaling (the paper's defect 2, docs/model.md).** Literally,
$\theta = (\alpha, \beta, \gamma)$ and
$\phi = \Delta t\,[d_{33}\dot V, -|\dot V| h, -\dot V |h|]$ in metres: then
$|\phi|^2 \approx 10^{-14}$, the gain $\gamma_0/(\beta_0+|\phi|^2)\,e\,\phi$ moves
$\theta$ by ~1e-18 per sample, and the paper's $\alpha = 10$ lies outside the ball
$|\theta| \le M_\theta = 3$ it projects onto. The project runs the law on scaled
variables, $\tilde h = h/h_s$ and $\tilde\theta_i = \theta_i / s_i$, for which eq. (7)
holds exactly: $\tilde h(k) = \tilde h(k-1) + \tilde\phi^T\tilde\theta$ with
$\tilde\phi_i = s_i \phi_i / h_s$. The choice, made from the data before the law runs
(no knowledge of the answer):

- $h_s = \max_k |h(k) - h(k-1)|$, the largest per-sample increment of h;
- $s_i \propto h_s / \mathrm{rms}(\phi_i)$: each scaled regressor component has the
  same rms over the record (a diagonal preconditioner: unscaled, the beta and gamma
  components are ~100x weaker than alpha's and their directions converge ~1e4x
  slower);
- one common factor so that $\max_k |\tilde\phi(k)| = $ `phi_max` = 2. With Table 1's
  $\gamma_0 = 25$, $\beta_0 = 1000$ the per-sample gain
  $\gamma_0 |\tilde\phi|^2/(\beta_0 + |\tilde\phi|^2)$ then never exceeds 0.1, far
  inside the normalised-gradient stability limit of 2 (which needs $|\tilde\phi|^2 <
  87$). Measured trade-off (triangle drive, 100 kHz): `phi_max` = 7 (gain <= 1.2)
  converges on exact h in ~10 cycles but weights recent samples so heavily that the
  h-recovery errors at each drive corner move the final estimate (alpha 23 % low on a
  noise-free 1 MHz record); `phi_max` = 2 needs ~75 cycles (``passes`` repeats a
  record) and lands within 1.5 % on the same record.

The scaled truth then has a norm of order 1 (the scales make every term of eq. 7
comparable), inside $M_\theta = 3$: the projection bounds the estimate without
excluding the answer (:class:`AdaptiveResult` records whether it ever acted).

**The filtered law** (:func:`filtered_identify`, :mod:`idm_jax._adaptive_filtered`) runs
the same law on both sides of the Bouc-Wen law passed through one stable filter, so
that no derivative of $x_p$ is taken: on noisy records it is the one to use.

**Regressor.** `regressor="midpoint"` (default) evaluates the h-terms of $\phi$ at
$(h(k-1) + h(k))/2$, the measured values on either side of the step: the discrete
model is then second-order accurate in the voltage step, and the estimates are not
biased by the Euler error of eq. (7) (~$\beta\Delta V/2$, about 1 % at 100 kHz).
`regressor="euler"` is eq. (7) as printed.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from ._errors import AdaptiveError
from ._params import IDMParams
from ._savgol import default_window, savgol
from .io import Recording

#: Peak of the first (alpha) regressor component; fixes the length scale h_s.
PHI_MAX = 2.0


def _fixed_body_samples(rec, needs: str) -> tuple[np.ndarray, float]:
    """``(t from 0, dt)`` of a uniformly sampled fixed-body recording, else an
    AdaptiveError (`needs`: what requires the uniform sampling)."""
    if not isinstance(rec, Recording):
        raise AdaptiveError(f"expected an idm_jax.io.Recording, got {type(rec).__name__}")
    if rec.experiment != "fixed_body":
        raise AdaptiveError(
            f"{rec.name}: the adaptive law needs a fixed_body recording (x = x_p, eq. 6), "
            f"got a {rec.experiment!r} one"
        )
    t = np.asarray(rec.t - rec.t[0], dtype=float)
    dts = np.diff(t)
    dt = float(np.median(dts))
    if np.max(np.abs(dts - dt)) > 1e-6 * dt + 1e-15:
        raise AdaptiveError(
            f"{rec.name}: {needs} need uniform sampling; resample the recording first"
        )
    return t, dt


def _check_passes(passes) -> int:
    if not (isinstance(passes, (int, np.integer)) and passes >= 1):
        raise AdaptiveError(f"passes must be a positive integer, got {passes!r}")
    return int(passes)


def recover_h(
    rec: Recording,
    params: IDMParams | None = None,
    *,
    window: int | None = None,
    polyorder: int = 4,
    use_drive: bool = True,
):
    r"""The Bouc-Wen state from a fixed-body recording via eq. (6).

    $h = d_{33} V - x_p - (m_p \ddot x_p + c_p \dot x_p)/k_p$ with Savitzky-Golay
    estimates of $x_p$, $\dot x_p$, $\ddot x_p$ (see the module docstring).
    `use_drive`: take V from the recording's analytic ``drive`` when it has one (the
    ``V`` column is the 12-bit quantised command), else from the ``V`` column.

    **Returns:** ``(t, V, h)`` as numpy arrays (t from 0).
    """
    t, dt = _fixed_body_samples(rec, "Savitzky-Golay derivatives")
    p = IDMParams() if params is None else params
    d33, k_p, m_p, c_p = (float(getattr(p, n)) for n in ("d33", "k_p", "m_p", "c_p"))
    # a quarter period of the rig's PE mode (7.1 kHz with Table 1: 35 us)
    quarter = 0.25 * 2 * np.pi * np.sqrt(m_p / k_p)
    w = default_window(dt, quarter, polyorder) if window is None else int(window)
    x = savgol(rec.x, w, polyorder, 0, dt)
    v = savgol(rec.x, w, polyorder, 1, dt)
    a = savgol(rec.x, w, polyorder, 2, dt)
    if use_drive and rec.drive:
        V = np.asarray(rec.waveform().voltage(t))
    else:
        V = np.asarray(rec.V, dtype=float)
    h = d33 * V - x - (m_p * a + c_p * v) / k_p
    return t, V, h


# ---------------------------------------------------------------------------------------
# The projection law


@dataclasses.dataclass
class AdaptiveResult:
    """Tracking of the adaptive law: `theta` (n x 3) physical (alpha, beta, gamma) after
    each sample, `theta_scaled` the law's own (scaled) vector, `error` e(k) [m],
    `values` the final estimates, `t` [s], and the fixed quantities used."""

    t: np.ndarray
    theta: np.ndarray
    theta_scaled: np.ndarray
    error: np.ndarray
    h: np.ndarray
    V: np.ndarray
    values: dict[str, float]
    theta_scale: np.ndarray
    h_scale: float
    M_theta: float
    projected: bool = False  # whether the projection onto |theta~| <= M_theta ever acted

    def time_to_converge(self, target=None, tol: float = 0.01) -> float:
        """First time [s] after which every parameter stays within `tol` of `target`
        (default: the final estimate), relative to max(|target_i|, 1e-2 of the largest
        scaled target times the parameter's scale: the law's own units, so that a
        parameter near zero is not held to a relative tolerance). inf when it never
        settles."""
        target = np.asarray(
            [self.values[n] for n in ("alpha", "beta", "gamma")]
            if target is None
            else [target[n] for n in ("alpha", "beta", "gamma")]
            if isinstance(target, dict)
            else target,
            dtype=float,
        )
        scale = np.abs(np.asarray(self.theta_scale, dtype=float))
        floor = 1e-2 * np.max(np.abs(target) / scale) * scale
        ok = np.all(np.abs(self.theta - target) <= tol * np.maximum(np.abs(target), floor), axis=1)
        if not ok[-1]:
            return float("inf")
        bad = np.flatnonzero(~ok)
        return float(self.t[0] if bad.size == 0 else self.t[min(bad[-1] + 1, ok.size - 1)])


def regressor_matrix(h, V, d33, midpoint: bool = True):
    """The raw regressor of eq. (7) in metres, one row per step k-1 -> k:
    ``[d33 dV, -|dV| h, -dV |h|]`` with h at k-1 (euler) or the step's midpoint."""
    xp = jnp if isinstance(h, jax.Array) else np
    dV = xp.diff(V)
    h_reg = 0.5 * (h[:-1] + h[1:]) if midpoint else h[:-1]
    return xp.stack([d33 * dV, -xp.abs(dV) * h_reg, -dV * xp.abs(h_reg)], axis=1)


def _project(mu, M):
    norm = jnp.sqrt(jnp.sum(mu**2))
    return jnp.where(norm <= M, mu, M * mu / jnp.maximum(norm, 1e-300))


@functools.partial(jax.jit, static_argnames=("midpoint",))
def projection_law(
    h, V, theta0, scale, h_scale, d33, gamma0, beta0, M_theta, midpoint: bool = True
):
    r"""Run eqs. (8)-(9) over the samples (one `lax.scan`, jitted).

    **Arguments:** `h` [m] and `V` [V] sample arrays; `theta0` the scaled start
    vector; `scale` the parameter scales $(s_\alpha, s_\beta, s_\gamma)$; `h_scale`
    [m]; `d33` [m/V]; Table 1's `gamma0`, `beta0`, `M_theta`.

    **Returns:** ``(theta_scaled (n-1, 3), e (n-1,))``: the scaled estimate after each
    step and the a-priori estimation error $e(k) = \hat h(k) - h(k)$ in units of h_scale.
    """
    hs = h / h_scale
    phi = regressor_matrix(h, V, d33, midpoint) * scale[None, :] / h_scale
    h_prev, h_next = hs[:-1], hs[1:]

    def step(theta, inp):
        ph, hp, hn = inp
        h_hat = hp + ph @ theta
        e = h_hat - hn
        mu = theta - gamma0 / (beta0 + ph @ ph) * e * ph
        theta = _project(mu, M_theta)
        return theta, (theta, e)

    _, (thetas, errors) = jax.lax.scan(step, theta0, (phi, h_prev, h_next))
    return thetas, errors


def adaptive_identify(
    rec_or_h,
    params: IDMParams | None = None,
    *,
    theta0=None,
    theta_scale=None,
    gamma0=None,
    beta0=None,
    M_theta=None,
    window: int | None = None,
    polyorder: int = 4,
    regressor: str = "midpoint",
    passes: int = 1,
    use_drive: bool = True,
    phi_max: float = PHI_MAX,
    h_scale: float | None = None,
) -> AdaptiveResult:
    """Identify alpha, beta, gamma with the paper's projection law.

    **Arguments:**

    - `rec_or_h`: a fixed-body :class:`~idm_jax.io.Recording` (h is recovered through
      eq. 6, see :func:`recover_h`), or a tuple ``(t, V, h)`` of arrays when h is known.
    - `params`: the rig's constants (d33, k_p, m_p, c_p, and Table 1's M_theta, beta0,
      gamma0 unless given here); default the package's defaults (docs/model.md).
    - `theta0`: physical start (alpha, beta, gamma), default (0, 0, 0).
    - `theta_scale`: the scales $s_i$ of the law's parameter vector (default: chosen
      from the data, see the module docstring); `phi_max` the peak scaled regressor;
      `h_scale` [m] the length scale of h (default: its largest per-sample step).
      ``theta_scale=(1, 1, 1), h_scale=1.0`` is the law exactly as printed.
    - `regressor`: ``"midpoint"`` (default) or ``"euler"`` (eq. 7 as printed).
    - `passes`: run over the record this many times (the estimate carries over).

    **Returns:** an :class:`AdaptiveResult`.
    """
    p = IDMParams() if params is None else params
    if isinstance(rec_or_h, Recording):
        t, V, h = recover_h(rec_or_h, p, window=window, polyorder=polyorder, use_drive=use_drive)
    else:
        try:
            t, V, h = (np.asarray(a, dtype=float) for a in rec_or_h)
        except (TypeError, ValueError):
            raise AdaptiveError(
                "pass a fixed_body Recording or a tuple (t, V, h) of arrays"
            ) from None
        if not (t.shape == V.shape == h.shape and t.ndim == 1 and t.size >= 2):
            raise AdaptiveError(
                f"t, V, h must be 1-D arrays of one length >= 2, got "
                f"{t.shape}, {V.shape}, {h.shape}"
            )
    for name, a in (("t", t), ("V", V), ("h", h)):
        if not np.all(np.isfinite(a)):
            raise AdaptiveError(f"{name} holds NaN or inf")
    if regressor not in ("midpoint", "euler"):
        raise AdaptiveError(f"regressor must be 'midpoint' or 'euler', got {regressor!r}")
    passes = _check_passes(passes)
    d33 = float(p.d33)
    midpoint = regressor == "midpoint"
    raw = regressor_matrix(h, V, d33, midpoint)
    peak = np.max(np.abs(raw), axis=0)
    h_scale = float(np.max(np.abs(np.diff(h)))) if h_scale is None else float(h_scale)
    if not (np.all(peak > 0) and h_scale > 0):
        raise AdaptiveError("the voltage or h is constant: nothing excites the hysteresis")
    if theta_scale is None:
        # balance the components (equal rms), then fix the overall size so that the
        # largest |phi~(k)| over the record is phi_max (see the module docstring)
        rms = np.sqrt(np.mean(raw**2, axis=0))
        scale = h_scale / rms
        scale *= float(phi_max) / np.max(np.linalg.norm(raw * scale / h_scale, axis=1))
    else:
        scale = np.asarray(theta_scale, dtype=float)
    g0 = float(p.gamma0 if gamma0 is None else gamma0)
    b0 = float(p.beta0 if beta0 is None else beta0)
    M = float(p.M_theta if M_theta is None else M_theta)
    th0 = np.zeros(3) if theta0 is None else np.asarray(theta0, dtype=float) / scale
    thetas, errs = [], []
    th = jnp.asarray(th0)
    for _ in range(int(passes)):
        T, E = projection_law(
            jnp.asarray(h),
            jnp.asarray(V),
            th,
            jnp.asarray(scale),
            h_scale,
            d33,
            g0,
            b0,
            M,
            midpoint=midpoint,
        )
        th = T[-1]
        thetas.append(np.asarray(T))
        errs.append(np.asarray(E))
    T = np.concatenate(thetas)
    E = np.concatenate(errs) * h_scale
    dt_total = t[-1] - t[0]
    tt = np.concatenate([t[1:] + k * (dt_total + (t[1] - t[0])) for k in range(int(passes))])
    phys = T * scale[None, :]
    values = dict(zip(("alpha", "beta", "gamma"), map(float, phys[-1])))
    norms = np.linalg.norm(T, axis=1)
    return AdaptiveResult(
        t=tt,
        theta=phys,
        theta_scaled=T,
        error=E,
        h=h,
        V=V,
        values=values,
        theta_scale=scale,
        h_scale=h_scale,
        M_theta=M,
        projected=bool(np.any(norms >= M * (1 - 1e-12))),
    )


def filtered_identify(
    rec: Recording,
    params: IDMParams | None = None,
    *,
    bandwidth: float | None = None,
    theta0=None,
    gamma0=None,
    beta0=None,
    M_theta=None,
    passes: int = 1,
    phi_max: float = PHI_MAX,
) -> AdaptiveResult:
    r"""Identify alpha, beta, gamma with the projection law on the *filtered* model
    (:mod:`idm_jax._adaptive_filtered`): both sides of the Bouc-Wen law through the
    filter $\lambda^4/(s+\lambda)^4$, so no derivative of the measured $x_p$ is taken.

    **Arguments:** `rec` a fixed-body recording (its `V` column is the command as the
    DA converter holds it, its `x` the PE end from rest at 0); `params` the rig's
    constants (d33, k_p, m_p, c_p; Table 1's gamma0, beta0, M_theta unless given);
    `bandwidth` the filter's corner [rad/s] (default the PE mode's
    $\sqrt{k_p/m_p}$); `theta0` the physical start (default 0); `passes` runs over the
    record (the estimate carries over, the model state and the filters restart at rest).

    **Returns:** an :class:`AdaptiveResult` (`h` the model's state along the last pass,
    `error` the a-priori error of the filtered model times the sample interval [m]).
    """
    from . import _adaptive_filtered as F

    t, dt = _fixed_body_samples(rec, "the filters")
    passes = _check_passes(passes)
    p = IDMParams() if params is None else params
    d33, k_p, m_p, c_p = (float(getattr(p, n)) for n in ("d33", "k_p", "m_p", "c_p"))
    lam = float(np.sqrt(k_p / m_p) if bandwidth is None else bandwidth)
    if not (np.isfinite(lam) and lam > 0):
        raise AdaptiveError(f"bandwidth must be a positive number [rad/s], got {bandwidth!r}")
    V = np.asarray(rec.V, dtype=float)
    x = np.asarray(rec.x, dtype=float)
    z = F.filtered_target(V, x, d33, m_p, c_p, k_p, lam, dt)
    dV = np.diff(V, prepend=0.0)
    # scales from the data: regressors with h replaced by its bound d33 V, balanced
    hb = d33 * V
    proxy = np.stack([d33 * dV, -np.abs(dV) * hb, -dV * np.abs(hb)], axis=1)
    phi = F.impulse_response_samples(proxy, lam, dt)
    rms = np.sqrt(np.mean(phi**2, axis=0))
    z_scale = float(np.max(np.abs(z)))
    if not (np.all(rms > 0) and z_scale > 0):
        raise AdaptiveError("the voltage or x_p is constant: nothing excites the hysteresis")
    scale = z_scale / rms
    scale *= float(phi_max) / np.max(np.linalg.norm(phi * scale / z_scale, axis=1))
    Phi, _, _ = F.discretise(lam, dt)
    _, B = F.chain(lam)
    g0 = float(p.gamma0 if gamma0 is None else gamma0)
    b0 = float(p.beta0 if beta0 is None else beta0)
    M = float(p.M_theta if M_theta is None else M_theta)
    th = jnp.asarray(np.zeros(3) if theta0 is None else np.asarray(theta0, float) / scale)
    thetas, errs = [], []
    for _ in range(int(passes)):
        T, E, H = F.filtered_law(
            jnp.asarray(z),
            jnp.asarray(dV),
            th,
            jnp.asarray(scale),
            z_scale,
            d33,
            jnp.asarray(Phi),
            jnp.asarray(B),
            g0,
            b0,
            M,
        )
        th = T[-1]
        thetas.append(np.asarray(T))
        errs.append(np.asarray(E))
    T = np.concatenate(thetas)
    span = t[-1] + dt
    tt = np.concatenate([t + k * span for k in range(int(passes))])
    phys = T * scale[None, :]
    return AdaptiveResult(
        t=tt,
        theta=phys,
        theta_scaled=T,
        error=np.concatenate(errs) * z_scale * dt,
        h=np.asarray(H),
        V=V,
        values=dict(zip(("alpha", "beta", "gamma"), map(float, phys[-1]))),
        theta_scale=scale,
        h_scale=z_scale * dt,
        M_theta=M,
        projected=bool(np.any(np.linalg.norm(T, axis=1) >= M * (1 - 1e-12))),
    )


__all__ = [
    "AdaptiveError",
    "AdaptiveResult",
    "adaptive_identify",
    "filtered_identify",
    "projection_law",
    "recover_h",
    "savgol",
]
