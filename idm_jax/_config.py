"""Float64 for the model.

The IDM mixes positions of 1e-9 m with voltages of 1e2 V and stiffnesses of 1e7 N/m:
float32 (7 digits) cannot hold a nanometre step on a micrometre stroke. ``import
idm_jax`` therefore turns on ``jax_enable_x64``, as documented in the README. Set the
environment variable ``IDM_JAX_NO_X64=1`` *before* the import to leave your JAX
setting alone; every entry point then raises :class:`X64Error` with the fix instead of computing
in float32.
"""

from __future__ import annotations

import os

import jax

from ._errors import IDMError


class X64Error(IDMError, RuntimeError):
    """Raised when idm_jax is called while JAX runs in float32."""


def enable_x64() -> None:
    """Turn on float64 in JAX (what ``import idm_jax`` does unless told not to)."""
    jax.config.update("jax_enable_x64", True)


def require_x64() -> None:
    """Raise a clear error if float64 is off."""
    if not jax.config.read("jax_enable_x64"):
        raise X64Error(
            "idm_jax needs float64 (nanometre positions beside 100 V voltages), but "
            "jax_enable_x64 is off. Call idm_jax.enable_x64() (or "
            "jax.config.update('jax_enable_x64', True)) before building parameters."
        )


if os.environ.get("IDM_JAX_NO_X64", "0") not in ("1", "true", "yes"):
    enable_x64()
