r"""The IDM's equations of motion as pure functions (docs/model.md, eqs. 3, 4a, 4b, 5, 6).

Stepping IDM, state $y = (x_1, v_1, x_2, v_2, h, z)$:

$$m_1 \ddot x_1 = -c_p (v_1 - v_2) - k_p (x_1 - x_2) + (F_p - k_p h) - F_f$$
$$m_2 \ddot x_2 = -c_p (v_2 - v_1) - k_p (x_2 - x_1) - (F_p - k_p h)$$

with $F_p = k_p d_{33} V$, Bouc-Wen `h` (:mod:`idm_jax._hysteresis`) and Leuven friction
`z`, $F_f$ (:mod:`idm_jax._friction`). Eq. (4b) is the weight's own equation (the paper
prints 4a twice). Fixed-body rig (eq. 6), state $(x_p, v_p, h)$:
$m_p \ddot x_p + c_p \dot x_p + k_p x_p = F_p - k_p h$.

The rates are written for a step $(dt, dV)$ of time and voltage — the system is
control-affine, $dy = F(y, V)\,dt + G(y)\,dV$ — so the same code serves the physical
vector field ($dt = 1$, $dV = \dot V$) and the phase-time one used by the solver.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._friction import leuven_bristle_rate, leuven_force
from ._hysteresis import bouc_wen_rate
from ._params import IDMParams

STATE_NAMES = ("x1", "v1", "x2", "v2", "h", "z")
FIXED_STATE_NAMES = ("xp", "vp", "h")
# Typical magnitudes [m, m/s, m, m/s, m, m]: the solver works in y / STATE_SCALE.
STATE_SCALE = (1e-6, 1e-3, 1e-6, 1e-3, 1e-6, 1e-6)
FIXED_STATE_SCALE = (1e-6, 1e-3, 1e-6)


def piezo_force(V, p: IDMParams) -> Float[Array, ""]:
    r"""$F_p = E_p d_{33} A_p V / l = k_p d_{33} V$ [N] (with Table 2, $E_p A_p/l = k_p$)."""
    return p.k_p * p.d33 * V


def friction_rates(z, v, p: IDMParams):
    r"""Bristle rate $\dot z$ [m/s] and friction force $F_f$ [N] at sliding velocity v."""
    zdot = leuven_bristle_rate(z, v, p.sigma0, p.F_s, p.F_c, p.v_s, p.n)
    return zdot, leuven_force(z, zdot, v, p.sigma0, p.sigma1, p.sigma2)


def idm_rates(
    y: Float[ArrayLike, " 6"],
    V: Float[ArrayLike, ""],
    dt: Float[ArrayLike, ""],
    dV: Float[ArrayLike, ""],
    p: IDMParams,
    F1: Float[ArrayLike, ""] = 0.0,
    F2: Float[ArrayLike, ""] = 0.0,
    v_track: Float[ArrayLike, ""] = 0.0,
) -> Float[Array, " 6"]:
    r"""Increment of $y = (x_1, v_1, x_2, v_2, h, z)$ for a step `dt` [s] and `dV` [V].

    `F1`, `F2` [N] are extra external forces on the main body and the weight (zero in
    the paper's model; effects use them). `v_track` [m/s] is the track's velocity
    (zero: a rigid track); friction acts on the sliding velocity $v_1 - v_{track}$.
    Returns $F(y, V)\,dt + G(y)\,dV$.
    """
    x1, v1, x2, v2, h, z = (y[i] for i in range(6))
    zdot, Ff = friction_rates(z, v1 - v_track, p)
    spring = p.c_p * (v1 - v2) + p.k_p * (x1 - x2)
    drive = piezo_force(V, p) - p.k_p * h
    a1 = (-spring + drive - Ff + F1) / p.m1
    a2 = (spring - drive + F2) / p.m2
    dh = bouc_wen_rate(h, dV, p.alpha, p.beta, p.gamma, p.d33)
    return jnp.stack([v1 * dt, a1 * dt, v2 * dt, a2 * dt, dh, zdot * dt])


def fixed_body_rates(y, V, dt, dV, p: IDMParams, F=0.0) -> Float[Array, " 3"]:
    r"""Increment of $(x_p, v_p, h)$ for the fixed-body rig, eq. (6) (`F` [N]: an extra
    force on the PE end, zero in the paper's model)."""
    xp, vp, h = y[0], y[1], y[2]
    ap = (piezo_force(V, p) - p.k_p * h - p.c_p * vp - p.k_p * xp + F) / p.m_p
    dh = bouc_wen_rate(h, dV, p.alpha, p.beta, p.gamma, p.d33)
    return jnp.stack([vp * dt, ap * dt, dh])


def idm_vector_field(t, y, args) -> Float[Array, " 6"]:
    r"""$\dot y = f(t, y, \text{args})$ in physical time, args = ``(params, waveform)``.

    Suitable for `diffrax.ODETerm` with a waveform whose slope is finite (triangle,
    sampled); :func:`idm_jax.simulate` integrates in phase time instead, which also
    handles the ellipse's infinite end slope.
    """
    params, waveform = args
    d = waveform.drive(waveform.tau_of_t(t))
    return idm_rates(y, d.V, 1.0, d.dV / d.dt, params)


def fixed_body_vector_field(t, y, args) -> Float[Array, " 3"]:
    r"""Fixed-body rig vector field in physical time, args = ``(params, waveform)``."""
    params, waveform = args
    d = waveform.drive(waveform.tau_of_t(t))
    return fixed_body_rates(y, d.V, 1.0, d.dV / d.dt, params)
