"""The non-public names of diffrax and equinox this package uses, each guarded.

diffrax and equinox are pinned to version ranges (pyproject.toml), not to one
release, and these names are not their public API: they may move. Each is imported
from where the tested releases keep it; if it has moved, the local equivalent below,
written from public JAX with the same arithmetic, is used instead (the controllers
must step exactly as ``diffrax.ClipStepSizeController`` does; tests check that the
two agree), so the package keeps working; only the unrolled solvers' vmapped first
step may get slower (see :func:`public_unvmap_any`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


@jax.custom_jvp
def public_nextafter(x):
    """The floating point number after `x` (denormals flushed: JAX runs DAZ)."""
    x = jnp.asarray(x)
    return jnp.where(x == 0, jnp.finfo(x.dtype).tiny, jnp.nextafter(x, jnp.inf))


@public_nextafter.defjvp
def _nextafter_jvp(primals, tangents):
    return public_nextafter(primals[0]), tangents[0]


@jax.custom_jvp
def public_prevbefore(x):
    """The floating point number before `x`."""
    x = jnp.asarray(x)
    return jnp.where(x == 0, -jnp.finfo(x.dtype).tiny, jnp.nextafter(x, -jnp.inf))


@public_prevbefore.defjvp
def _prevbefore_jvp(primals, tangents):
    return public_prevbefore(primals[0]), tangents[0]


def public_unvmap_any(x):
    """Any element true. (equinox's version also looks across vmapped lanes, which
    keeps a ``lax.cond`` a cond under vmap; this one is batched: the cond then
    evaluates both branches. Correct, slower.)"""
    return jnp.any(x)


def public_clip_t(t, i, ts, before: bool):
    """``min(t, ts[i])`` with ``ts[len(ts)] = inf``; just before ``ts[i]`` if `before`."""
    n = ts.shape[0]
    _t = jnp.inf if n == 0 else jnp.where(i >= n, jnp.inf, ts[jnp.minimum(i, n - 1)])
    if before:
        _t = prevbefore(_t)
    return jnp.minimum(_t, t)


def public_bump_next_t0(next_t0, ts):
    """A step that ended at or just before a jump of `ts` restarts just after it."""
    after = nextafter(next_t0)
    made_jump1 = jnp.any(after == ts)
    made_jump2 = jnp.any(next_t0 == ts)
    next_t0 = jnp.where(made_jump1, nextafter(after), next_t0)
    next_t0 = jnp.where(made_jump2, after, next_t0)
    return next_t0, made_jump1 | made_jump2


try:  # the helpers diffrax itself steps with (tested: equinox 0.13)
    from equinox.internal import nextafter, prevbefore, unvmap_any
except ImportError:  # pragma: no cover - a future equinox
    nextafter, prevbefore, unvmap_any = (  # type: ignore[assignment]
        public_nextafter,
        public_prevbefore,
        public_unvmap_any,
    )

try:  # ClipStepSizeController's own helpers (tested: diffrax 0.7)
    from diffrax._step_size_controller.clip import _bump_next_t0 as bump_next_t0, _clip_t as clip_t
except ImportError:  # pragma: no cover - a future diffrax
    bump_next_t0, clip_t = public_bump_next_t0, public_clip_t  # type: ignore[assignment]

__all__ = ["bump_next_t0", "clip_t", "nextafter", "prevbefore", "unvmap_any"]
