r"""Tsitouras' 5(4) pair with its stages unrolled: diffrax's Tsit5, one fused step.

diffrax's Runge-Kutta solvers run their stages as an inner while loop (so that reverse
mode can checkpoint them): on a CPU every stage then pays that loop's bookkeeping
(~11 small XLA kernels: the tableau row, the stage buffer's dynamic updates, the loop
test), about half of a step of the IDM's 6-state field. :class:`UnrolledTsit5` is the
same method — diffrax's own tableau, FSAL, error estimate and 5th-order interpolant —
written as straight-line code, which XLA fuses into a few kernels per step:

$$k_i = h\,f\big(t_0 + c_i h,\ y_0 + \textstyle\sum_{j<i} a_{ij} k_j\big),\quad
  y_1 = y_0 + \textstyle\sum_i b_i k_i,\quad e = \textstyle\sum_i \hat b_i k_i .$$

It is a :class:`diffrax.AbstractAdaptiveSolver` like any other (any step-size
controller, `SaveAt`, events); it needs an :class:`diffrax.ODETerm` on an array state,
and it is meant for forward mode (`diffrax.ForwardMode`, this package's default
adjoint): under a reverse-mode adjoint nothing is checkpointed within a step.
"""

from __future__ import annotations

from typing import ClassVar

import diffrax
import equinox.internal as eqxi
import jax
import jax.numpy as jnp

# diffrax 0.7.2's own coefficients and interpolant (private names: pinned version)
from diffrax._solver.tsit5 import _Tsit5Interpolation, _tsit5_tableau

_A = tuple(tuple(float(a) for a in row) for row in _tsit5_tableau.a_lower)
_C = tuple(float(c) for c in _tsit5_tableau.c)
_B_ERR = tuple(float(b) for b in _tsit5_tableau.b_error)


def _combo(coefs, ks):
    out = coefs[0] * ks[0]
    for a, k in zip(coefs[1:], ks[1:]):
        if a != 0.0:
            out = out + a * k
    return out


class UnrolledTsit5(diffrax.AbstractAdaptiveSolver):
    """Tsit5 with its seven stages as straight-line code (see the module docstring).

    Agrees with ``diffrax.Tsit5()`` step for step up to rounding (the same tableau in
    another summation order)."""

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar = _Tsit5Interpolation

    def order(self, terms):
        return 5

    def init(self, terms, t0, t1, y0, args):
        # (first step?, the field at the start of the step: FSAL)
        return jnp.array(True), jnp.zeros_like(y0)

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        first, f0 = solver_state
        need = first | made_jump
        # after a jump (a corner of the drive) or on the first step the stored field is
        # stale; the cond's predicate is unbatched so that a vmapped solve evaluates
        # the extra field only when some lane needs it
        f0 = jax.lax.cond(eqxi.unvmap_any(need),
                          lambda: jnp.where(need, terms.vf(t0, y0, args), f0),
                          lambda: f0)
        h = terms.contr(t0, t1)
        ks = [f0 * h]
        y1 = y0
        for c, row in zip(_C, _A):
            yi = y0 + _combo(row, ks)
            fi = terms.vf(t0 + c * h, yi, args)
            ks.append(fi * h)
            y1 = yi  # Tsit5's last stage is at y1 (c = 1, a = b): FSAL
        f1 = fi
        y_err = _combo(_B_ERR, ks)
        dense = dict(y0=y0, y1=y1, k=jnp.stack(ks))
        return y1, y_err, dense, (jnp.array(False), f1), diffrax.RESULTS.successful
