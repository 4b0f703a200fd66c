r"""The spring–slider: a slider on a track, pulled through a spring whose far end moves
at a constant velocity, with the package's Leuven/LuGre friction law
(:mod:`idm_jax._friction`) and, optionally, the growth of static friction with the
time the contact has spent at rest (rate-and-state "aging").

State $y = (s, v, z, \theta)$: the spring's stretch $s$ [m] (the measured force is
$F = k s$), the slider's velocity $v$ [m/s], the bristle deflection $z$ [m] and the
contact age $\theta$ [s]:

$$\dot s = v_d - v,\qquad m\dot v = k s - F_f,\qquad
  F_f = \sigma_0 z + \sigma_1 \dot z + \sigma_2 v,$$
$$\dot z = v - |v|\,\frac{\sigma_0 z}{g(v,\theta)},\qquad
  g = F_c + (F_s(\theta) - F_c)\,e^{-(v/v_s)^2},$$
$$\dot\theta = 1 - \frac{|v|\,\theta}{D_c},\qquad
  F_s(\theta) = N\,\big(\mu_s + b\,\ln(1 + \theta/\theta_c)\big),\quad F_c = \mu_k N.$$

With $b = 0$ (the default) the age is carried but acts on nothing: the law is the
package's LuGre (Leuven with $n = 1$). At rest the age grows like time; sliding a
distance $D_c$ renews the contact ($\theta \to D_c/|v|$). The second extension, creep,
adds a level that grows with the logarithm of the sliding rate (the direct effect of
rate-and-state friction), $a N \ln(1 + |v|/v_c)$ in $g$: a contact loaded below its
static level then creeps at a rate that grows exponentially with the load.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._friction import leuven_force

#: The fitted constants of the slider's friction: name -> (default, unit, description).
SLIDER_FRICTION = {
    "mu_s": (0.35, "-", "static friction coefficient at a fresh contact (F_s = mu_s N)"),
    "mu_k": (0.3, "-", "kinetic friction coefficient (F_c = mu_k N)"),
    "v_s": (1e-3, "m/s", "Stribeck velocity"),
    "sigma0": (3e4, "N/m", "bristle (contact) stiffness"),
    "sigma1": (30.0, "N s/m", "bristle damping"),
    "sigma2": (0.0, "N s/m", "viscous friction"),
    "b": (0.0, "-", "aging: growth of mu_s per e-fold of the contact age"),
    "D_c": (1e-5, "m", "aging: the slip distance that renews the contact"),
    "a": (0.0, "-", "creep: growth of the friction level per e-fold of the sliding rate"),
    "v_c": (1e-6, "m/s", "creep: the sliding rate above which the level grows"),
}
#: The age scale of the aging law [s]: ages much shorter than this do not strengthen.
THETA_C = 1e-3


class SliderFriction(eqx.Module):
    """The slider's friction constants (:data:`SLIDER_FRICTION`), float64 leaves."""

    mu_s: Float[Array, ""]
    mu_k: Float[Array, ""]
    v_s: Float[Array, ""]
    sigma0: Float[Array, ""]
    sigma1: Float[Array, ""]
    sigma2: Float[Array, ""]
    b: Float[Array, ""]
    D_c: Float[Array, ""]
    a: Float[Array, ""]
    v_c: Float[Array, ""]

    def __init__(self, **values):
        unknown = sorted(set(values) - set(SLIDER_FRICTION))
        if unknown:
            raise ValueError(
                f"unknown slider friction constant(s) {unknown}: use {list(SLIDER_FRICTION)}"
            )
        for k, (default, _, _) in SLIDER_FRICTION.items():
            setattr(self, k, jnp.asarray(values.get(k, default), dtype=float))

    def replace(self, **values) -> SliderFriction:
        return SliderFriction(**{**self.to_floats(), **values})

    def to_floats(self) -> dict[str, float]:
        return {k: float(getattr(self, k)) for k in SLIDER_FRICTION}


class SliderRig(eqx.Module):
    """One run's rig: slider mass `m` [kg], normal load `N` [N], spring `k` [N/m],
    drive velocity `v_d` [m/s]."""

    m: Float[Array, ""]
    N: Float[Array, ""]
    k: Float[Array, ""]
    v_d: Float[Array, ""]


#: typical magnitudes of (s, v, z, theta) by which the solver's state is divided
def state_scale(rig: SliderRig, fr: SliderFriction):
    F = fr.mu_s * rig.N
    return jnp.stack([F / rig.k, jnp.asarray(1e-2), F / fr.sigma0, jnp.asarray(1.0)])


def level(v, F_s, F_c, fr: SliderFriction, rig: SliderRig):
    r"""The friction level $g = F_c + (F_s - F_c)e^{-(v/v_s)^2} + a N \ln(1 + |v|/v_c)$ [N]."""
    return (
        F_c
        + (F_s - F_c) * jnp.exp(-((v / fr.v_s) ** 2))
        + fr.a * rig.N * jnp.log1p(jnp.abs(v) / fr.v_c)
    )


def rates(t, y, args):
    """The spring–slider's state rates (module docstring)."""
    fr, rig = args
    s, v, z, theta = y[0], y[1], y[2], y[3]
    F_s = rig.N * (fr.mu_s + fr.b * jnp.log1p(jnp.maximum(theta, 0.0) / THETA_C))
    F_c = fr.mu_k * rig.N
    g = level(v, F_s, F_c, fr, rig)
    zdot = v - jnp.abs(v) * fr.sigma0 * z / g
    F_f = leuven_force(z, zdot, v, fr.sigma0, fr.sigma1, fr.sigma2)
    return jnp.stack(
        [rig.v_d - v, (rig.k * s - F_f) / rig.m, zdot, 1.0 - jnp.abs(v) * theta / fr.D_c]
    )


def at_rest(F0, age, rig: SliderRig, fr: SliderFriction):
    """The state of a slider at rest (stuck) under spring force `F0` [N], its contact
    `age` [s] old: the bristle carries the spring's force."""
    v0 = rig.v_d * rig.k / (rig.k + fr.sigma0)  # the slider creeps on the bristle spring
    return jnp.stack([F0 / rig.k, v0, F0 / fr.sigma0, jnp.asarray(age, dtype=float)])


def sliding(F0, rig: SliderRig, fr: SliderFriction):
    """The state of a slider in steady sliding at the drive velocity, spring force `F0`."""
    g = level(rig.v_d, fr.mu_s * rig.N, fr.mu_k * rig.N, fr, rig)
    return jnp.stack([F0 / rig.k, rig.v_d, g / fr.sigma0, fr.D_c / rig.v_d])


#: rtol = atol on the scaled state; the step budget per segment
RTOL = 1e-6
MAX_STEPS = 200_000


def spring_force(fr: SliderFriction, rig: SliderRig, y0, ts, *, max_steps: int = MAX_STEPS):
    r"""The spring force $F = k s$ [N] at the times `ts` [s] (``ts[0]`` the start, state
    `y0`), Tsit5 with PID control at rtol = atol = 1e-6 on the scaled state, forward-mode
    differentiable. Returns ``(F, ok)``, `ok` False when the solve failed."""
    scale = state_scale(rig, fr)

    def field(t, u, args):
        return rates(t, u * scale, args) / scale

    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(field),
        diffrax.Tsit5(),
        t0=ts[0],
        t1=ts[-1],
        dt0=None,
        y0=y0 / scale,
        args=(fr, rig),
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=diffrax.PIDController(rtol=RTOL, atol=RTOL, pcoeff=0.3, icoeff=0.4),
        max_steps=max_steps,
        adjoint=diffrax.ForwardMode(),
        throw=False,
    )
    F = rig.k * sol.ys[:, 0] * scale[0]
    ok = (sol.result == diffrax.RESULTS.successful) & jnp.all(jnp.isfinite(F))
    return jnp.where(jnp.isfinite(F), F, 0.0), ok


spring_force_batch = jax.vmap(spring_force, in_axes=(None, 0, 0, 0))
