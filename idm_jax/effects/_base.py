"""Helpers shared by the effect modules."""

from __future__ import annotations

import math

import jax.numpy as jnp

# A first-order filter with a time constant below this is replaced by this one: the
# explicit solver would otherwise need steps shorter than the time constant. 1 us is a
# corner frequency of 160 kHz, far above anything the IDM's 3 ms cycle can show.
TAU_MIN = 1e-6


def filter_rate(target, state, tau, dt):
    """Increment of a first-order lag with time constant `tau` towards `target`."""
    return (target - state) / jnp.maximum(tau, TAU_MIN) * dt


def second_order_rates(x, u, w, tau, k2, dt):
    r"""Increments ``(du, dw)`` over `dt` of the stage $k_2\tau^2\ddot u + \tau\dot u + u = x$
    (state $u$, its rate $w = \dot u$): second order while $k_2\tau >$ :data:`TAU_MIN`,
    else the first-order lag of :func:`filter_rate` with ``dw = 0``."""
    t = jnp.maximum(tau, TAU_MIN)
    b = k2 * t * t
    floor = t * TAU_MIN
    second = b > floor
    du = jnp.where(second, w * dt, filter_rate(x, u, tau, dt))
    dw = jnp.where(second, (x - u - t * w) / jnp.maximum(b, floor) * dt, 0.0)
    return du, dw


def pe_force_internal(y, V, p):
    """The net force [N] the PE exerts on the main body (positive pushes it forward)."""
    x1, v1, x2, v2, h = y[0], y[1], y[2], y[3], y[4]
    return p.k_p * (p.d33 * V - h - (x1 - x2)) - p.c_p * (v1 - v2)


def second_order_report(tau: float, k2: float) -> dict[str, float]:
    r"""The report of a stage $k_2\tau^2\ddot u + \tau\dot u + u = $ input: `tau` [s],
    `k2`, the -3 dB bandwidth `f_c` [Hz] and, when second order, the natural frequency
    `f_n` [Hz] and damping ratio `zeta`."""
    out = {"tau": tau, "k2": k2}
    if tau <= 0:
        return {**out, "f_c": float("inf")}
    b = max(k2, 0.0) * tau * tau
    if b <= tau * TAU_MIN:  # first order
        return {**out, "f_c": 1.0 / (2 * math.pi * tau)}
    # |H(jw)|^2 = 1/2: b^2 x^2 + (tau^2 - 2b) x - 1 = 0 for x = w^2
    q = tau * tau - 2 * b
    x = (-q + math.sqrt(q * q + 4 * b * b)) / (2 * b * b)
    return {
        **out,
        "f_c": math.sqrt(x) / (2 * math.pi),
        "f_n": 1.0 / (2 * math.pi * math.sqrt(b)),
        "zeta": 1.0 / (2.0 * math.sqrt(k2)),
    }
