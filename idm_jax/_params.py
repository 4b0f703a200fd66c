"""Parameters of the IDM (docs/model.md: Table 2 of the paper, plus the assumed values)."""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._errors import IDMError

# name -> (default, unit, description, assumed?)
PARAMETER_TABLE: dict[str, tuple[float, str, str, bool]] = {
    "A_p": (2.5e-5, "m^2", "cross-section of the PE", False),
    "c_p": (25.0, "N s/m", "damping of the PE", False),
    "d33": (1.24e-7, "m/V", "effective stack coefficient (free stroke per volt)", False),
    "E_p": (2.216e10, "N/m^2", "Young's modulus of the PE", False),
    "k_p": (2.77e7, "N/m", "stiffness of the PE (E_p A_p / l)", False),
    "l": (2e-2, "m", "length of the PE", False),
    "m1": (175.75e-3, "kg", "main body", False),
    "m2": (15e-3, "kg", "weight", False),
    "m_p": (19.25e-3, "kg", "PE equivalent mass plus weight (identification rig, eq. 6)", False),
    "n": (1.0, "-", "Leuven transition exponent", False),
    "mu_s": (0.55, "-", "static friction coefficient (F_s = mu_s N)", False),
    "mu_k": (0.45, "-", "kinetic friction coefficient (F_c = mu_k N)", False),
    "N": (1.871, "N", "normal load; assumed (m1 + m2) g, not given in the paper", True),
    "sigma0": (1e6, "N/m", "bristle stiffness; assumed, not given in the paper", True),
    "v_s": (1e-3, "m/s", "Stribeck velocity; assumed, not given in the paper", True),
    "sigma1": (300.0, "N s/m", "micro-viscous (bristle damping) coefficient", False),
    "sigma2": (1.0, "N s/m", "viscous friction coefficient", False),
    "alpha": (0.06253, "-", "Bouc-Wen alpha (the paper's values scaled to its 9.4 % loss)", False),
    "beta": (3.752e-4, "1/V", "Bouc-Wen beta (the paper's values scaled to its 9.4 % loss)", False),
    "gamma": (
        -3.752e-4,
        "1/V",
        "Bouc-Wen gamma (the paper's values scaled to its 9.4 % loss)",
        False,
    ),
    "M_theta": (3.0, "-", "projection radius of the adaptation law (Table 1)", False),
    "beta0": (1000.0, "-", "adaptation-law constant beta0 (Table 1)", False),
    "gamma0": (25.0, "-", "adaptation-law constant gamma0 (Table 1)", False),
}

#: The paper's identified Bouc-Wen values read literally (h in metres, V in volts): they
#: make k_p h about nine times F_p and the drive step *backwards* (docs/model.md, defect
#: 3). ``IDMParams(**LITERAL_BOUC_WEN)`` or ``idm simulate --literal-bouc-wen``.
LITERAL_BOUC_WEN = {"alpha": 10.0, "beta": 0.06, "gamma": -0.06}
#: The defaults: the literal values divided by one common regressor scaling, chosen so
#: that the forward ellipse loses the paper's 9.4 % of its step (``idm reproduce``).
CHOSEN_BOUC_WEN = {"alpha": 0.06253, "beta": 3.752e-4, "gamma": -3.752e-4}

POSITIVE = ("A_p", "E_p", "k_p", "l", "m1", "m2", "m_p", "n", "N", "sigma0", "v_s")
NON_NEGATIVE = ("c_p", "mu_s", "mu_k", "sigma1", "sigma2")


class ParameterError(IDMError, ValueError):
    """A parameter is missing, unknown or outside its physical range."""


def _is_concrete(x) -> bool:
    try:
        np.asarray(x)
        return True
    except Exception:  # a tracer under jit / vmap / grad
        return False


class IDMParams(eqx.Module):
    r"""All constants of the IDM, in SI units, as a pytree of float64 scalars.

    Keyword arguments named as the model's symbols (docs/model.md) override the defaults::

        IDMParams(alpha=0.0, sigma0=2e6)

    Every field is a JAX array leaf, so any parameter can be differentiated, vmapped
    or fitted (pick the fitted ones with ``eqx.partition``). Values the paper does not
    give (`N`, `sigma0`, `v_s`) are marked *assumed* in :data:`PARAMETER_TABLE`.
    Friction levels follow from the normal load: $F_s = \mu_s N$, $F_c = \mu_k N$.
    """

    A_p: Float[Array, ""]
    c_p: Float[Array, ""]
    d33: Float[Array, ""]
    E_p: Float[Array, ""]
    k_p: Float[Array, ""]
    l: Float[Array, ""]
    m1: Float[Array, ""]
    m2: Float[Array, ""]
    m_p: Float[Array, ""]
    n: Float[Array, ""]
    mu_s: Float[Array, ""]
    mu_k: Float[Array, ""]
    N: Float[Array, ""]
    sigma0: Float[Array, ""]
    v_s: Float[Array, ""]
    sigma1: Float[Array, ""]
    sigma2: Float[Array, ""]
    alpha: Float[Array, ""]
    beta: Float[Array, ""]
    gamma: Float[Array, ""]
    M_theta: Float[Array, ""]
    beta0: Float[Array, ""]
    gamma0: Float[Array, ""]

    names: ClassVar[tuple[str, ...]] = tuple(PARAMETER_TABLE)

    def __init__(self, **overrides):
        unknown = sorted(set(overrides) - set(PARAMETER_TABLE))
        if unknown:
            raise ParameterError(
                f"unknown parameter(s) {', '.join(unknown)}; known symbols are "
                f"{', '.join(PARAMETER_TABLE)} (docs/model.md)"
            )
        for name, (default, *_rest) in PARAMETER_TABLE.items():
            value = overrides.get(name, default)
            setattr(self, name, jnp.asarray(value, dtype=float))

    def __check_init__(self):
        for name in POSITIVE + NON_NEGATIVE:
            value = getattr(self, name)
            if not _is_concrete(value):
                continue
            v = np.asarray(value)
            if not np.all(np.isfinite(v)):
                raise ParameterError(f"parameter {name} = {v} is not finite")
            if name in POSITIVE and np.any(v <= 0):
                raise ParameterError(
                    f"parameter {name} = {v} must be positive "
                    f"({PARAMETER_TABLE[name][2]}, unit {PARAMETER_TABLE[name][1]})"
                )
            if name in NON_NEGATIVE and np.any(v < 0):
                raise ParameterError(f"parameter {name} = {v} must be >= 0")

    # Derived quantities ---------------------------------------------------------
    @property
    def F_s(self) -> Float[Array, ""]:
        """Maximum static friction force mu_s N [N]."""
        return self.mu_s * self.N

    @property
    def F_c(self) -> Float[Array, ""]:
        """Coulomb friction force mu_k N [N]."""
        return self.mu_k * self.N

    def replace(self, **changes) -> IDMParams:
        """A copy with some parameters changed (names as in docs/model.md)."""
        return IDMParams(**{**self.to_dict(), **changes})

    def to_dict(self) -> dict[str, Array]:
        return {name: getattr(self, name) for name in PARAMETER_TABLE}

    def to_floats(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in PARAMETER_TABLE}


def parameter_names() -> tuple[str, ...]:
    return tuple(PARAMETER_TABLE)


__all__ = [
    "CHOSEN_BOUC_WEN",
    "IDMParams",
    "LITERAL_BOUC_WEN",
    "ParameterError",
    "PARAMETER_TABLE",
    "parameter_names",
]
