r"""`sensor_lowpass`: the displacement sensor's finite bandwidth.

The reading $s$ lags the true position $x$ (x1, or x_p in the fixed-body rig):

$$\tau_s \dot s = x - s, \qquad f_c = \frac{1}{2\pi\tau_s}$$

`tau` [s], null value 0 (the sensor reads $x$). One extra state, $s$ [m]. The report
gives the corner frequency `f_c` [Hz]. Acts in both experiments; it changes only the
measurement, never the motion.
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp
from jaxtyping import Array, Float

from .._model import AbstractEffect
from ._base import filter_rate


class SensorLowpass(AbstractEffect):
    """First-order sensor: time constant `tau` [s] (0 = ideal sensor)."""

    tau: Float[Array, ""]

    name: ClassVar[str] = "sensor_lowpass"
    n_states: ClassVar[int] = 1
    state_scale: ClassVar[tuple[float, ...]] = (1e-6,)
    acts_on_fixed_body: ClassVar[bool] = True
    param_info: ClassVar[dict] = {"tau": ("log", 3e-5)}
    probe: ClassVar[dict] = {"tau": 1e-5}
    units: ClassVar[dict] = {"tau": "s", "f_c": "Hz"}

    def __init__(self, tau=0.0):
        self.tau = jnp.asarray(tau, dtype=float)

    def state_rates(self, t, y, ye, V, dt, dV, params):
        # y[0] is the measured coordinate and y[1] its velocity in both experiments; the
        # ideal sensor's state tracks x exactly.
        on = self.tau > 0
        return jnp.stack([jnp.where(on, filter_rate(y[0], ye[0], self.tau, dt), y[1] * dt)])

    def measure(self, t, x, y, ye, params):
        # Written as a correction so that it composes with a gain placed before it.
        return jnp.where(self.tau > 0, x + (ye[0] - y[0]), x)

    def report(self) -> dict[str, float]:
        tau = float(self.tau)
        return {"f_c": 1.0 / (2 * jnp.pi * tau) if tau > 0 else float("inf"), "tau": tau}
