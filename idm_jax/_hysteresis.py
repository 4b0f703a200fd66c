r"""Bouc-Wen hysteresis of the PE (Low & Guo form, eq. 3 of the paper).

$$\dot h = \alpha\, d_{33} \dot V - \beta\, |\dot V|\, h - \gamma\, \dot V\, |h|$$

`h` [m] is the stroke the PE loses to hysteresis: its free stroke is $d_{33} V - h$.
The right-hand side is homogeneous of degree one in $\dot V$, so the law is written
for an increment $dV$ (volts per unit of whatever parameter the solver integrates in):
$dh = \alpha d_{33}\, dV - \beta |dV| h - \gamma\, dV |h|$. This is what makes `h`
rate independent, and what lets the solver integrate the steep end of the ellipse
drive in a phase variable where $dV$ stays finite.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float


def bouc_wen_rate(
    h: Float[ArrayLike, ""],
    dV: Float[ArrayLike, ""],
    alpha: Float[ArrayLike, ""],
    beta: Float[ArrayLike, ""],
    gamma: Float[ArrayLike, ""],
    d33: Float[ArrayLike, ""],
) -> Float[Array, ""]:
    r"""$dh = \alpha d_{33}\,dV - \beta |dV| h - \gamma\, dV |h|$.

    **Arguments:** `h` hysteresis state [m]; `dV` voltage rate [V/s] (or increment);
    `alpha` [-], `beta`, `gamma` [1/V], `d33` [m/V].

    **Returns:** $\dot h$ [m/s] (or the increment of `h` for the increment `dV`).
    """
    return alpha * d33 * dV - beta * jnp.abs(dV) * h - gamma * dV * jnp.abs(h)


def bouc_wen_static_limit(alpha, beta, gamma, d33, increasing: bool = True):
    r"""Bound of `h` along a long monotone sweep: $h_\infty = \alpha d_{33}/(\beta\pm\gamma)$.

    For increasing voltage and $h>0$, $dh/dV = \alpha d_{33} - (\beta+\gamma) h$ (and
    $\beta-\gamma$ for decreasing voltage with $h<0$). Infinite when the sum is zero.
    """
    s = beta + gamma if increasing else beta - gamma
    return jnp.where(s > 0, alpha * d33 / jnp.where(s > 0, s, 1.0), jnp.inf)
