r"""`piezo_creep`: slow drift of the PE's extension under constant voltage.

A Kelvin-Voigt creep element in series with the stack: the free stroke becomes
$d_{33} V - h + c$, with

$$\tau_c \dot c = k_c\, d_{33} V - c$$

so after a voltage step the extension grows by the fraction `k_c` [-] with time
constant `tau_c` [s]. Null value `k_c = 0` (no creep, the paper's model); `tau_c` is
a shape parameter (default 20 ms, fitted in the refit). One extra state, $c$ [m].
Acts in both experiments (in the fixed-body rig it moves $x_p$ directly).
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp
from jaxtyping import Array, Float

from .._model import AbstractEffect


class PiezoCreep(AbstractEffect):
    """Creep fraction `k_c` [-] (0 = none) with time constant `tau_c` [s]."""

    k_c: Float[Array, ""]
    tau_c: Float[Array, ""]

    name: ClassVar[str] = "piezo_creep"
    n_states: ClassVar[int] = 1
    state_scale: ClassVar[tuple[float, ...]] = (1e-7,)
    acts_on_fixed_body: ClassVar[bool] = True
    param_info: ClassVar[dict] = {"k_c": ("linear", 0.02), "tau_c": ("log", 0.02)}
    probe: ClassVar[dict] = {"k_c": 0.02}
    fit_fields: ClassVar[tuple] = ("k_c", "tau_c")
    units: ClassVar[dict] = {"k_c": "-", "tau_c": "s"}

    def __init__(self, k_c=0.0, tau_c=0.02):
        self.k_c = jnp.asarray(k_c, dtype=float)
        self.tau_c = jnp.asarray(tau_c, dtype=float)

    def stroke(self, t, ye, V, params):
        return ye[0]

    def state_rates(self, t, y, ye, V, dt, dV, params):
        return jnp.stack([(self.k_c * params.d33 * V - ye[0]) / self.tau_c * dt])

    def report(self) -> dict[str, float]:
        return {"k_c": float(self.k_c), "tau_c": float(self.tau_c)}
