"""The superellipse fall in phase time: the unit fall, its inverse and the fall with
its rates in closed form (the hot path of every solver step), as used by
:class:`idm_jax.waveforms.Superellipse` (phase time: see :mod:`idm_jax.waveforms`)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

_TINY = 1e-300
_LOG_TINY = float(np.log(_TINY))


def _pow(x, e):
    # x**e for x >= 0 with finite derivatives at x = 0 (in x and in e).
    return jnp.maximum(x, _TINY) ** e


def _fall_unit(sigma, p):
    """Unit superellipse fall in phase variable sigma in [0, 1].

    Returns (s, F): physical fraction s of the segment and F = (1 - s^p)^(1/p), both
    smooth in sigma with finite derivatives (see :mod:`idm_jax.waveforms`).
    """
    # Clamp to [0, 1] with `where` (jnp.clip halves the derivative at the bounds).
    sigma = jnp.where(sigma < 0.0, 0.0, jnp.where(sigma > 1.0, 1.0, sigma))
    ge1 = p >= 1.0
    # Each branch sees an exponent from its own range ("double where"), so the branch
    # that is not selected has finite derivatives of every order used here.
    pa = jnp.where(ge1, p, 1.0)
    pb = jnp.where(ge1, 0.5, p)
    # p >= 1: s = 1 - w^p, F = w * q^(1/p), q = (1 - s^p) / (1 - s) in [1, p].
    w = 1.0 - sigma
    u = _pow(w, pa)
    s_a = 1.0 - u
    # 1 - s^p: via expm1/log1p while u = 1 - s is small (no cancellation), directly
    # otherwise (no log of zero at s = 0).
    small = u < 0.5
    u_s = jnp.where(small, u, 0.25)
    one_minus_sp = jnp.where(small, -jnp.expm1(pa * jnp.log1p(-u_s)), 1.0 - _pow(s_a, pa))
    big = u > 1e-200
    q = jnp.where(big, one_minus_sp / jnp.where(big, u, 1.0), pa)
    F_a = w * q ** (1.0 / pa)
    # p < 1: s = sigma^(1/p), F = (1 - sigma)^(1/p).
    s_b = _pow(sigma, 1.0 / pb)
    F_b = _pow(w, 1.0 / pb)
    return jnp.where(ge1, s_a, s_b), jnp.where(ge1, F_a, F_b)


def _fall_sigma_of_s(s, p):
    """Inverse of the phase map: sigma such that s(sigma) = s."""
    s = jnp.where(s < 0.0, 0.0, jnp.where(s > 1.0, 1.0, s))
    ge1 = p >= 1.0
    pa = jnp.where(ge1, p, 1.0)
    pb = jnp.where(ge1, 0.5, p)
    sig_a = 1.0 - _pow(1.0 - s, 1.0 / pa)
    sig_b = _pow(s, pb)
    return jnp.where(ge1, sig_a, sig_b)


def _once(*xs):
    """The arrays xs (same shape) behind one ``optimization_barrier``: XLA evaluates them
    once, in a kernel of their own, instead of fusing (and re-evaluating) their chain of
    transcendental functions into each consumer (measured in a 64-lane vmapped batch:
    0.44x the step time of the old 17-function fall, 0.86x without the barriers)."""
    out = jax.lax.optimization_barrier(jnp.stack(xs))
    return tuple(out[i] for i in range(len(xs)))


@jax.custom_jvp
def _one_minus(value, x):
    """``value`` (= 1 - x, computed more accurately elsewhere), differentiated as 1 - x."""
    return value


@_one_minus.defjvp
def _one_minus_jvp(primals, tangents):
    return _one_minus(*primals), -tangents[1]


@jax.custom_jvp
def _exp_neg(value, x):
    """``value`` (= exp(-x), computed as a quotient), differentiated as exp(-x)."""
    return value


@_exp_neg.defjvp
def _exp_neg_jvp(primals, tangents):
    out = _exp_neg(*primals)
    return out, -out * tangents[1]


def _closed_fall(sigma, p: float):
    """(s, ds/dsigma, F, dF/dsigma) of the fall for an exact p = 2 (ellipse) or p = 1
    (triangle): the values of :func:`_fall_with_rates` in closed form (to round-off),
    used when p is a compile-time constant (idm_jax._fold).

    - p = 2: w = 1 - sigma, s = 1 - w^2, F = (1 - s^2)^(1/2) = w sqrt(2 - w^2),
      ds = 2 w, dF = -2 s / sqrt(2 - w^2);
    - p = 1: s = sigma, F = 1 - sigma, ds = 1, dF = -1.
    """
    inside = (sigma >= 0.0) & (sigma <= 1.0)
    sigma = jnp.where(sigma < 0.0, 0.0, jnp.where(sigma > 1.0, 1.0, sigma))
    z = jnp.where(inside, 1.0, 0.0)  # the clamped (constant) region has zero rates
    w = 1.0 - sigma
    if p == 1.0:
        return sigma, z, w, -z
    u = w * w
    r = jnp.sqrt(2.0 - u)
    s = 1.0 - u
    return s, 2.0 * z * w, w * r, -2.0 * z * s / r


def _fall_with_rates(sigma, p):
    """(s, ds/dsigma, F, dF/dsigma) of :func:`_fall_unit`, with the rates in closed form.

    The same values as ``jax.jvp`` of :func:`_fall_unit` (to round-off; and exact at the
    segment ends, where the jvp of the clamps gave 0 for the triangle). This runs in
    every stage of every solver step, so it evaluates 8 transcendental functions, each
    once: the p >= 1 and p < 1 forms share one chain (a ``where`` selects the
    *arguments*, never between two evaluated branches), every power is an exp of a
    shared log, and with a = p (p >= 1) or 1/p (p < 1):

    - p >= 1: u = w^p (w = 1 - sigma), s = 1 - u, ds = a w^(a-1); with L = log s
      = log1p(-u), 1 - s^p = -expm1(a L), q = (1 - s^p)/u in [1, p], F = w q^(1/a),
      dF = -a s^(a-1) q^(1/a) / q;
    - p < 1: s = sigma^a, ds = a sigma^(a-1); with L = log w = log1p(-sigma),
      F = w w^(a-1), dF = -a w^(a-1) (q = 1).

    A zero base (sigma = 0 or 1) is read as _TINY (log _TINY, a constant), as in
    :func:`_pow`: every value and every derivative (in sigma and p) is finite there.
    (benchmarks/profile_step.py --check compares this with the earlier 17-function
    form.) The kernel boundaries are chosen with :func:`_once`; 1/q is computed as
    u/(1 - s^p) (a second use of q would make XLA split the chain on its own) and
    differentiated as exp(-log q), consistently with q^(1/p) = exp(log q / p).
    """
    if isinstance(p, float) and p in (1.0, 2.0):  # folded into the solve (idm_jax._fold)
        return _closed_fall(sigma, p)
    inside = (sigma >= 0.0) & (sigma <= 1.0)
    sigma = jnp.where(sigma < 0.0, 0.0, jnp.where(sigma > 1.0, 1.0, sigma))
    ge1 = p >= 1.0
    a = jnp.where(ge1, p, 1.0 / jnp.where(ge1, 1.0, p))
    w = 1.0 - sigma
    # x1^a and x1^(a-1), x1 = w (p >= 1) or sigma (p < 1)
    x1 = jnp.maximum(jnp.where(ge1, w, sigma), _TINY)
    l1 = jnp.log(x1)
    P1 = jnp.exp(a * l1)  # u (p >= 1) or s (p < 1)
    R1 = jnp.exp((a - 1.0) * l1)
    P1, R1 = _once(P1, R1)
    # L = log s (p >= 1) or log w (p < 1), both as a log1p; log _TINY where s or w is 0
    s_a = 1.0 - P1
    pos = jnp.where(ge1, s_a > 0.0, w > 0.0)
    L = jnp.where(pos, jnp.log1p(jnp.where(pos, jnp.where(ge1, -P1, -sigma), -0.5)), _LOG_TINY)
    (L,) = _once(L)
    R2 = jnp.exp((a - 1.0) * L)  # s^(p-1) (p >= 1) or w^(a-1) (p < 1)
    # 1 - s^p (p >= 1): the value from expm1, its derivatives from s^p = s s^(p-1) (the
    # jvp of expm1, (expm1(x) + 1) dx, loses them where s^p is below round-off)
    G = _one_minus(-jnp.expm1(a * L), jnp.where(pos, s_a, _TINY) * R2)
    R2, G = _once(R2, G)
    big = ge1 & (P1 > 1e-200)
    pa = jnp.where(ge1, a, 1.0)
    q = jnp.where(big, G / jnp.where(big, P1, 1.0), pa)
    lq = jnp.log(q)
    Q = jnp.exp(lq / a)  # q^(1/p); 1 for p < 1
    inv_q = _exp_neg(jnp.where(big, P1 / jnp.where(big, G, 1.0), 1.0 / pa), lq)  # 1/q
    z = jnp.where(inside, 1.0, 0.0)  # the clamped (constant) region has zero rates
    s = jnp.where(ge1, s_a, P1)
    F = jnp.where(ge1, w * Q, jnp.maximum(w, _TINY) * R2)
    return _once(s, z * a * R1, F, -z * a * R2 * Q * inv_q)
