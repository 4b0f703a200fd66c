"""The base class of every error and warning idm_jax raises on purpose.

``except idm_jax.IDMError`` catches all of them (and nothing from a bug or another
library). Each class keeps a standard base too (``ValueError`` for bad input,
``RuntimeError`` for a failed computation, ``UserWarning`` for a warning), so code
written against those keeps working. This module imports nothing heavy: the ``idm``
command line uses it before JAX is loaded.
"""

from __future__ import annotations


class IDMError(Exception):
    """Base of idm_jax's exceptions and warnings.

    Warnings derive from it as well as from :class:`UserWarning`: under
    ``warnings.simplefilter("error")`` they are raised, and ``except IDMError`` then
    catches them too.
    """


class DesignError(IDMError, ValueError):
    """A design constraint or option is inconsistent."""


class AdaptiveError(IDMError, ValueError):
    """Bad input to the adaptive identification (:mod:`idm_jax.adaptive`)."""


__all__ = ["AdaptiveError", "IDMError"]
