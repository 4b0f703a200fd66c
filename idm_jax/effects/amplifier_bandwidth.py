r"""`amplifier_bandwidth`: the PE sees the command through a first-order low-pass.

The amplifier drives a capacitive load, so its output lags the command:

$$\tau_a \dot V_{pe} = V - V_{pe}, \qquad f_c = \frac{1}{2\pi\tau_a}$$

`tau` [s] is the time constant (null value 0: the PE sees the command, the paper's
model); the report gives the corner frequency `f_c` [Hz]. One extra state,
$V_{pe}$ [V]. It acts in the stepping and in the fixed-body experiment. The hysteresis
and the piezo force both see $V_{pe}$.
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp
from jaxtyping import Array, Float

from .._model import AbstractEffect
from ._base import filter_rate


class AmplifierBandwidth(AbstractEffect):
    """First-order amplifier: time constant `tau` [s] (0 = ideal amplifier)."""

    tau: Float[Array, ""]

    name: ClassVar[str] = "amplifier_bandwidth"
    n_states: ClassVar[int] = 1
    state_scale: ClassVar[tuple[float, ...]] = (100.0,)
    acts_on_fixed_body: ClassVar[bool] = True
    param_info: ClassVar[dict] = {"tau": ("log", 4e-5)}
    probe: ClassVar[dict] = {"tau": 1e-5}
    units: ClassVar[dict] = {"tau": "s", "f_c": "Hz"}

    def __init__(self, tau=0.0):
        self.tau = jnp.asarray(tau, dtype=float)

    def pe_voltage(self, t, V, dt, dV, ye, params):
        # The state's increment is the dV the PE sees (state_rates returns it), so an
        # ideal amplifier (tau = 0) tracks the command exactly.
        on = self.tau > 0
        u = ye[0]
        return jnp.where(on, u, V), jnp.where(on, filter_rate(V, u, self.tau, dt), dV)

    def state_rates(self, t, y, ye, V, dt, dV, params):
        return jnp.stack([dV])

    def report(self) -> dict[str, float]:
        tau = float(self.tau)
        return {"f_c": 1.0 / (2 * jnp.pi * tau) if tau > 0 else float("inf"), "tau": tau}
