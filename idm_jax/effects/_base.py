"""Helpers shared by the effect modules."""

from __future__ import annotations

import jax.numpy as jnp

# A first-order filter with a time constant below this is replaced by this one: the
# explicit solver would otherwise need steps shorter than the time constant. 1 us is a
# corner frequency of 160 kHz, far above anything the IDM's 3 ms cycle can show.
TAU_MIN = 1e-6


def filter_rate(target, state, tau, dt):
    """Increment of a first-order lag with time constant `tau` towards `target`."""
    return (target - state) / jnp.maximum(tau, TAU_MIN) * dt


def pe_force_internal(y, V, p):
    """The net force [N] the PE exerts on the main body (positive pushes it forward)."""
    x1, v1, x2, v2, h = y[0], y[1], y[2], y[3], y[4]
    return p.k_p * (p.d33 * V - h - (x1 - x2)) - p.c_p * (v1 - v2)
