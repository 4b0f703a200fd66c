r"""Leuven friction on the main body (eq. 5 of the paper; LuGre for n = 1).

Stribeck curve, bristle state and friction force, with $v = v_1$ (the track is fixed):

$$g(v) = F_c + (F_s - F_c)\, e^{-(|v|/v_s)^2}$$
$$\dot z = v - |v|\,\mathrm{sgn}(F_h(z))\,\left|\frac{F_h(z)}{g(v)}\right|^n$$
$$F_f = F_h(z) + \sigma_1 \dot z + \sigma_2 v$$

The rate law is eq. (5a) rewritten without $1/s(v)$, algebraically equal and finite at
$v = 0$. The hysteresis function is $F_h(z) = \sigma_0 z$ (so $n = 1$ gives LuGre).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float


def stribeck(v, F_s, F_c, v_s) -> Float[Array, ""]:
    r"""$g(v) = F_c + (F_s - F_c) \exp(-(|v|/v_s)^2)$ [N]."""
    return F_c + (F_s - F_c) * jnp.exp(-((v / v_s) ** 2))


def _abs_pow(x, n):
    # |x|^n, with a gradient that stays finite at x = 0 for n >= 1.
    ax = jnp.abs(x)
    if isinstance(n, float) and n == 1.0:  # folded into the solve (idm_jax._fold)
        return ax
    safe = jnp.where(ax > 0, ax, 1.0)
    return jnp.where(ax > 0, safe**n, 0.0)


def leuven_bristle_rate(
    z: Float[ArrayLike, ""],
    v: Float[ArrayLike, ""],
    sigma0,
    F_s,
    F_c,
    v_s,
    n,
) -> Float[Array, ""]:
    r"""$\dot z = v - |v|\,\mathrm{sgn}(\sigma_0 z)\,|\sigma_0 z / g(v)|^n$ [m/s].

    **Arguments:** `z` bristle deflection [m]; `v` sliding velocity [m/s];
    `sigma0` [N/m]; `F_s`, `F_c` [N]; `v_s` [m/s]; `n` [-].
    """
    g = stribeck(v, F_s, F_c, v_s)
    Fh = sigma0 * z
    return v - jnp.abs(v) * jnp.sign(Fh) * _abs_pow(Fh / g, n)


def leuven_force(z, zdot, v, sigma0, sigma1, sigma2) -> Float[Array, ""]:
    r"""$F_f = \sigma_0 z + \sigma_1 \dot z + \sigma_2 v$ [N], opposing the motion."""
    return sigma0 * z + sigma1 * zdot + sigma2 * v


def leuven_steady_force(v, F_s, F_c, v_s, sigma2) -> Float[Array, ""]:
    r"""Friction at constant velocity: $\mathrm{sgn}(v)\, g(v) + \sigma_2 v$ [N] (n any)."""
    return jnp.sign(v) * stribeck(v, F_s, F_c, v_s) + sigma2 * v
