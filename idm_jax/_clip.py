r"""Step onto the drive's corners at a cost independent of how many there are.

The solver must step to just before and just after every corner of the waveform (a
kink of V(t): the end of the rise, the start of the fall, each cycle's end), where
the right-hand side is not smooth. ``diffrax.ClipStepSizeController(jump_ts=...)``
does that, but after *every* step it compares the new start time with *every* corner
(``jnp.any(t == jump_ts)``): with 2 corners per cycle that is O(cycles) work per step,
O(cycles^2) per solve — at 100 cycles already half of a step's time on this CPU, and
the solve's time grows faster than linearly in the number of cycles.

:class:`CornerClipController` is the same controller (same clipping, same
"prevbefore / nextafter" jump semantics, same state), except that the jump test looks
only at the corners next to the index the controller already tracks (the first corner
after the current time), which is where the step can have ended, and moves that index
on without a loop: O(1) per step, no inner while loops.
"""

from __future__ import annotations

import diffrax
import jax.numpy as jnp

# diffrax's helpers of ClipStepSizeController (guarded: see idm_jax._compat)
from ._compat import bump_next_t0, clip_t, nextafter, prevbefore


def _advance(t, ts, i):
    """The first index of `ts` with ``ts[index] > t``, from the previous one `i`, for a
    forward integration that crosses at most two corners per step (it never crosses
    one: every step is clipped to just before the next, then bumped just after it).
    diffrax's ``_find_idx_with_hint`` does this with two while loops."""
    n = ts.shape[0]

    def at(k):
        return jnp.where(k < n, ts[jnp.minimum(k, n - 1)], jnp.inf)

    i = i + (at(i) <= t).astype(i.dtype)
    return i + (at(i) <= t).astype(i.dtype)


class CornerClipController(diffrax.ClipStepSizeController):
    """``diffrax.ClipStepSizeController(controller, jump_ts=corners)`` with an O(1) jump
    test (see the module docstring). Only `jump_ts` is supported (no `step_ts`, no
    `store_rejected_steps`, no `callback_on_reject`), and only forward in time."""

    def __check_init__(self):
        if self.step_ts is not None or self.store_rejected_steps is not None:
            raise ValueError("CornerClipController supports jump_ts only")
        if self.jump_ts is None:
            raise ValueError("CornerClipController needs jump_ts (the corners)")

    def init(self, terms, t0, t1, y0, dt0, args, func, error_order):
        t1, state = super().init(terms, t0, t1, y0, dt0, args, func, error_order)
        # the corner table stays a constant of the loop (read from `self`), not a part of
        # the loop's state: only the index is carried
        i, _ = state.jump_info
        # (diffrax's state class, from the state its own init built: not imported)
        return t1, type(state)(None, (i, None), None, state.inner_state)

    def adapt_step_size(
        self, t0, t1, y0, y1_candidate, args, y_error, error_order, controller_state
    ):
        keep, next_t0, next_t1, made_jump, inner, result = self.controller.adapt_step_size(
            t0, t1, y0, y1_candidate, args, y_error, error_order, controller_state.inner_state
        )
        i, _ = controller_state.jump_info
        ts = jnp.asarray(self.jump_ts, dtype=jnp.result_type(t0))
        n = ts.shape[0]
        # the step ended at most at prevbefore(ts[i]); look at ts[i-1 .. i+1] only
        near = ts[jnp.clip(i + jnp.arange(-1, 2), 0, n - 1)]
        next_t0, jumped = bump_next_t0(next_t0, near)
        next_t1 = jnp.maximum(nextafter(next_t0), next_t1)
        i = _advance(next_t0, ts, i)
        next_t1 = clip_t(next_t1, i, ts, True)
        state = type(controller_state)(None, (i, None), None, inner)
        return keep, next_t0, next_t1, made_jump | jumped, state, result


def _next_corner(t, period, offsets):
    """The first corner ``k period + offsets[j]`` strictly after `t` (`offsets` sorted,
    in [0, period)), computed as the corner tables are (``k * period + offset``)."""
    k = jnp.floor(t / period)
    cand = k * period + offsets
    this = jnp.min(jnp.where(cand > t, cand, jnp.inf))
    return jnp.minimum(this, (k + 1.0) * period + offsets[0])


class PeriodicCornerClip(diffrax.ClipStepSizeController):
    r"""Step onto the corners of a periodic drive, $k P + o_j$ ($P$ the period, $o_j$
    the corners within one), without a table: the next corner is computed from the
    time, and only it is carried in the controller's state. The same steps as
    ``diffrax.ClipStepSizeController(jump_ts=corners)``, at a cost independent of the
    number of cycles and of a table's size. Forward in time only."""

    period: jnp.ndarray
    offsets: jnp.ndarray

    def __init__(self, controller, period, offsets):
        super().__init__(controller)
        self.period = jnp.asarray(period, dtype=float)
        self.offsets = jnp.sort(jnp.asarray(offsets, dtype=float))

    def init(self, terms, t0, t1, y0, dt0, args, func, error_order):
        t1, inner = self.controller.init(terms, t0, t1, y0, dt0, args, func, error_order)
        c = _next_corner(t0, self.period, self.offsets)
        return jnp.minimum(t1, prevbefore(c)), (c, inner)

    def adapt_step_size(
        self, t0, t1, y0, y1_candidate, args, y_error, error_order, controller_state
    ):
        c, inner = controller_state
        keep, next_t0, next_t1, made_jump, inner, result = self.controller.adapt_step_size(
            t0, t1, y0, y1_candidate, args, y_error, error_order, inner
        )
        next_t0, jumped = bump_next_t0(next_t0, c[None])
        next_t1 = jnp.maximum(nextafter(next_t0), next_t1)
        c = _next_corner(next_t0, self.period, self.offsets)
        next_t1 = jnp.minimum(next_t1, prevbefore(c))
        return keep, next_t0, next_t1, made_jump | jumped, (c, inner), result


def corner_clip(controller, waveform, cycles: int) -> diffrax.ClipStepSizeController:
    """`controller` (e.g. a ``diffrax.PIDController``) stepping onto `waveform`'s corners
    over `cycles`: :class:`PeriodicCornerClip` for a periodic drive (its
    ``corner_pattern()``), else :class:`CornerClipController` on the corner table."""
    pattern = waveform.corner_pattern()
    if pattern is not None:
        return PeriodicCornerClip(controller, *pattern)
    return CornerClipController(controller, jump_ts=waveform.corners(cycles))
