r"""`sensor_lowpass`: the displacement sensor's finite bandwidth.

The reading $s$ lags the true position $x$ (x1, or x_p in the fixed-body rig) through
a first- or second-order stage (a capacitive or interferometric probe's electronics
are often two-pole):

$$k_2\tau^2\,\ddot s + \tau\,\dot s + s = x$$

`tau` [s], null value 0 (the sensor reads $x$); `k2` [-] the second-order coefficient
relative to it (0, the default: first order, $f_c = 1/2\pi\tau$; 1/4: critically
damped, a double pole at $2/\tau$). Below $k_2\tau < $ `TAU_MIN` the stage is first
order. Two extra states, $s$ [m] and $\dot s$ [m/s]. The report gives the -3 dB
bandwidth `f_c` [Hz] (and `f_n`, `zeta` for a second-order stage). Acts in both
experiments; it changes only the measurement, never the motion.
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp
from jaxtyping import Array, Float

from .._model import AbstractEffect
from ._base import second_order_rates, second_order_report


class SensorLowpass(AbstractEffect):
    """Sensor low-pass: time constant `tau` [s] (0 = ideal sensor), second-order
    coefficient `k2` [-] (0 = first order)."""

    tau: Float[Array, ""]
    k2: Float[Array, ""]

    name: ClassVar[str] = "sensor_lowpass"
    n_states: ClassVar[int] = 2
    state_scale: ClassVar[tuple[float, ...]] = (1e-6, 1e-3)
    acts_on_fixed_body: ClassVar[bool] = True
    param_info: ClassVar[dict] = {"tau": ("log", 3e-5), "k2": ("linear", 0.25)}
    probe: ClassVar[dict] = {"tau": 1e-5}
    probe_shapes: ClassVar[tuple] = ({"k2": 0.25}, {"k2": 0.5}, {"k2": 1.0})
    fit_fields: ClassVar[tuple] = ("tau", "k2")
    units: ClassVar[dict] = {"tau": "s", "k2": "-", "f_c": "Hz", "f_n": "Hz", "zeta": "-"}

    def __init__(self, tau=0.0, k2=0.0):
        self.tau = jnp.asarray(tau, dtype=float)
        self.k2 = jnp.asarray(k2, dtype=float)

    def state_rates(self, t, y, ye, V, dt, dV, params):
        # y[0] is the measured coordinate and y[1] its velocity in both experiments; the
        # ideal sensor's state tracks x exactly.
        on = self.tau > 0
        ds, dw = second_order_rates(y[0], ye[0], ye[1], self.tau, self.k2, dt)
        return jnp.stack([jnp.where(on, ds, y[1] * dt), jnp.where(on, dw, 0.0)])

    def measure(self, t, x, y, ye, params):
        # Written as a correction so that it composes with a gain placed before it.
        return jnp.where(self.tau > 0, x + (ye[0] - y[0]), x)

    def report(self) -> dict[str, float]:
        return second_order_report(float(self.tau), float(self.k2))
