r"""Explicit Runge-Kutta pairs with their stages unrolled: diffrax's Tsit5, Dopri5 and
Dopri8, one fused step.

diffrax's Runge-Kutta solvers run their stages as an inner while loop (so that reverse
mode can checkpoint them): on a CPU every stage then pays that loop's bookkeeping
(~11 small XLA kernels: the tableau row, the stage buffer's dynamic updates, the loop
test), about half of a step of the IDM's 6-state field. :class:`UnrolledTsit5`,
:class:`UnrolledDopri5` and :class:`UnrolledDopri8` are the same methods — diffrax's own
tableaus, FSAL, error estimates and dense interpolants — written as straight-line code,
which XLA fuses into a few kernels per stage:

$$k_i = h\,f\big(t_0 + c_i h,\ y_0 + \textstyle\sum_{j<i} a_{ij} k_j\big),\quad
  y_1 = y_0 + \textstyle\sum_i b_i k_i,\quad e = \textstyle\sum_i \hat b_i k_i .$$

The dense output of :class:`UnrolledDopri8` is diffrax's interpolant rearranged by
powers of $\theta = (t - t_0)/h$: $y(\theta) = y_0 + \sum_{p=1}^{6} \theta^p c_p$ with
$c_p = \sum_i e_{ip} k_i$ formed inside the step: one array of seven vectors
($c_0 = y_0$) instead of the fourteen stacked stages. The step loop
(:func:`idm_jax._loop.integrate`) carries the dense output of the step it tried last
from step to step: on the IDM, 100 cycles saved at 100 samples per cycle, carrying the
stacked stages took 2.6x the time of carrying the coefficients (the same numbers to
1e-20).

Each is a :class:`diffrax.AbstractAdaptiveSolver` like any other (any step-size
controller, `SaveAt`, events); it needs an :class:`diffrax.ODETerm` on an array state,
and it is meant for forward mode (`diffrax.ForwardMode`, this package's default
adjoint): under a reverse-mode adjoint nothing is checkpointed within a step.
All three tableaus are "solution at the last stage" (c = 1, last row of a = b): the
last stage's field is the next step's first (FSAL).
"""

from __future__ import annotations

from typing import ClassVar

import diffrax
import jax
import jax.numpy as jnp

from ._compat import unvmap_any


def _coefficients(tableau):
    """(a rows, c, b_error) of a diffrax ButcherTableau as Python floats."""
    return (
        tuple(tuple(float(a) for a in row) for row in tableau.a_lower),
        tuple(float(c) for c in tableau.c),
        tuple(float(b) for b in tableau.b_error),
    )


def _combo(coefs, ks):
    out = coefs[0] * ks[0]
    for a, k in zip(coefs[1:], ks[1:]):
        if a != 0.0:
            out = out + a * k
    return out


def _dense_powers(eval_coeffs):
    """diffrax's dense output ``y0 + sum_i polyval(E[i], theta) theta k_i`` (E: stages x
    degree, highest power first) as rows of stage weights by power of theta, lowest first."""
    rows = [[float(e) for e in col] for col in zip(*eval_coeffs)]  # power 6, 5, ..., 1
    return tuple(tuple(r) for r in reversed(rows))


class PowerInterpolation(diffrax.AbstractLocalInterpolation):
    r"""$y(t) = \sum_{p\ge0} \theta^p c_p$, $\theta = (t - t_0)/(t_1 - t_0)$: a dense output
    whose coefficients `c` (powers x state; $c_0 = y_0$) the step has already formed."""

    t0: jax.Array
    t1: jax.Array
    c: jax.Array

    def evaluate(self, t0, t1=None, left: bool = True):
        del left
        if t1 is not None:
            return self.evaluate(t1) - self.evaluate(t0)
        same = self.t0 == self.t1
        theta = jnp.where(same, 0.0, t0 - self.t0) / jnp.where(same, 1.0, self.t1 - self.t0)
        acc = self.c[-1]
        for row in self.c[-2::-1]:  # Horner, highest power first
            acc = row + theta * acc
        return acc


class _UnrolledRK(diffrax.AbstractAdaptiveSolver):
    """The unrolled step of an FSAL, solution-at-the-last-stage explicit RK pair."""

    term_structure: ClassVar = diffrax.AbstractTerm
    _coeffs: ClassVar[tuple]
    _order: ClassVar[int]
    # stage weights of the dense output by power of theta (PowerInterpolation), or None:
    # the stacked stages for diffrax's own interpolant
    _dense: ClassVar[tuple | None] = None

    @property
    def compact_dense(self) -> bool:
        """Whether the step forms its dense output itself (:class:`PowerInterpolation`):
        what :func:`idm_jax._loop.integrate` carries from step to step."""
        return self._dense is not None

    def order(self, terms):
        return self._order

    def init(self, terms, t0, t1, y0, args):
        # (first step?, the field at the start of the step: FSAL)
        return jnp.array(True), jnp.zeros_like(y0)

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        A, C, B_ERR = self._coeffs
        first, f0 = solver_state
        need = first | made_jump
        # after a jump (a corner of the drive) or on the first step the stored field is
        # stale; the cond's predicate is unbatched so that a vmapped solve evaluates
        # the extra field only when some lane needs it
        f0 = jax.lax.cond(
            unvmap_any(need), lambda: jnp.where(need, terms.vf(t0, y0, args), f0), lambda: f0
        )
        h = terms.contr(t0, t1)
        ks = [f0 * h]
        y1 = y0
        for c, row in zip(C, A):
            yi = y0 + _combo(row, ks)
            fi = terms.vf(t0 + c * h, yi, args)
            ks.append(fi * h)
            y1 = yi  # the last stage is at y1 (c = 1, a = b): FSAL
        f1 = fi
        y_err = _combo(B_ERR, ks)
        if self._dense is None:
            dense = dict(y0=y0, y1=y1, k=jnp.stack(ks))
        else:
            # one array (y0 and the six coefficients): one selection per step in the loop
            dense = dict(c=jnp.stack([y0] + [_combo(row, ks) for row in self._dense]))
        return y1, y_err, dense, (jnp.array(False), f1), diffrax.RESULTS.successful


class UnrolledTsit5(_UnrolledRK):
    """Tsit5 with its seven stages as straight-line code (see the module docstring).

    Agrees with ``diffrax.Tsit5()`` step for step up to rounding (the same tableau in
    another summation order)."""

    interpolation_cls: ClassVar = diffrax.Tsit5.interpolation_cls  # diffrax's own interpolant
    _coeffs: ClassVar[tuple] = _coefficients(diffrax.Tsit5.tableau)
    _order: ClassVar[int] = 5


class UnrolledDopri5(_UnrolledRK):
    """Dormand-Prince 5(4), seven stages, unrolled: ``diffrax.Dopri5()`` step for step.

    Its error estimate is more cautious than Tsit5's on the IDM: at rtol = atol = 1e-6
    it keeps x1 within 1 nm over 100 cycles where Tsit5 needs 1e-7 (584 against 934
    steps per cycle, benchmarks/RESULTS.md)."""

    interpolation_cls: ClassVar = diffrax.Dopri5.interpolation_cls  # diffrax's own interpolant
    _coeffs: ClassVar[tuple] = _coefficients(diffrax.Dopri5.tableau)
    _order: ClassVar[int] = 5


class UnrolledDopri8(_UnrolledRK):
    """Dormand-Prince 8(5,3), fourteen stages (13 new fields per step), unrolled:
    ``diffrax.Dopri8()`` step for step. Fewest steps at a given accuracy (~380 per IDM
    cycle at 1e-6 for 0.1 nm after 100 cycles); its compile inlines the field 14 times.
    Dense output: diffrax's interpolant by powers of theta (:class:`PowerInterpolation`)."""

    interpolation_cls: ClassVar = PowerInterpolation
    _coeffs: ClassVar[tuple] = _coefficients(diffrax.Dopri8.tableau)
    _dense: ClassVar[tuple | None] = _dense_powers(diffrax.Dopri8.interpolation_cls.eval_coeffs)
    _order: ClassVar[int] = 8
