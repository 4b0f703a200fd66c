"""The root of the project's exceptions and warnings."""


class IDMError(Exception):
    """Base class of every error idm_jax raises on purpose (bad input, failed solve)."""


class IDMWarning(UserWarning):
    """Base class of idm_jax's warnings."""


__all__ = ["IDMError", "IDMWarning"]
