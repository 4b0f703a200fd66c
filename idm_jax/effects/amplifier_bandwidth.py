r"""`amplifier_bandwidth`: the PE sees the command through the amplifier's low-pass.

The amplifier drives a capacitive load, so its output lags the command; a first-order
(RC) stage or a second-order one (an amplifier with a feedback loop, ringing when
underdamped):

$$k_2\tau^2\,\ddot V_{pe} + \tau\,\dot V_{pe} + V_{pe} = V$$

`tau` [s] is the first-order time constant (null value 0: the PE sees the command, the
paper's model); `k2` [-] the second-order coefficient relative to it (0, the default:
first order, $f_c = 1/2\pi\tau$; 1/4: critically damped; 1/2: Butterworth). For
$k_2 > 0$ the natural frequency is $f_n = 1/(2\pi\tau\sqrt{k_2})$ and the damping
ratio $\zeta = 1/(2\sqrt{k_2})$. Below $k_2\tau < $ `TAU_MIN` (a second pole above
160 kHz) the stage is first order. The report gives the -3 dB bandwidth `f_c` [Hz],
and `f_n`, `zeta` for a second-order stage. Two extra states, $V_{pe}$ [V] and
$\dot V_{pe}$ [V/s]. It acts in the stepping and in the fixed-body experiment; the
hysteresis and the piezo force both see $V_{pe}$. The score test tries the first
order and three second-order shapes (`probe_shapes`).
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp
from jaxtyping import Array, Float

from .._model import AbstractEffect
from ._base import second_order_rates, second_order_report


class AmplifierBandwidth(AbstractEffect):
    """Amplifier low-pass: time constant `tau` [s] (0 = ideal amplifier), second-order
    coefficient `k2` [-] (0 = first order)."""

    tau: Float[Array, ""]
    k2: Float[Array, ""]

    name: ClassVar[str] = "amplifier_bandwidth"
    n_states: ClassVar[int] = 2
    state_scale: ClassVar[tuple[float, ...]] = (100.0, 1e7)
    acts_on_fixed_body: ClassVar[bool] = True
    param_info: ClassVar[dict] = {"tau": ("log", 4e-5), "k2": ("linear", 0.25)}
    probe: ClassVar[dict] = {"tau": 1e-5}
    probe_shapes: ClassVar[tuple] = ({"k2": 0.25}, {"k2": 0.5}, {"k2": 1.0})
    fit_fields: ClassVar[tuple] = ("tau", "k2")
    units: ClassVar[dict] = {"tau": "s", "k2": "-", "f_c": "Hz", "f_n": "Hz", "zeta": "-"}

    def __init__(self, tau=0.0, k2=0.0):
        self.tau = jnp.asarray(tau, dtype=float)
        self.k2 = jnp.asarray(k2, dtype=float)

    def pe_voltage(self, t, V, dt, dV, ye, params):
        # The first state's increment is the dV the PE sees (command_rates returns
        # it), so an ideal amplifier (tau = 0) tracks the command exactly.
        on = self.tau > 0
        du, _ = second_order_rates(V, ye[0], ye[1], self.tau, self.k2, dt)
        return jnp.where(on, ye[0], V), jnp.where(on, du, dV)

    def command_rates(self, t, V, dt, dV, ye, params):
        on = self.tau > 0
        du, dw = second_order_rates(V, ye[0], ye[1], self.tau, self.k2, dt)
        return jnp.stack([jnp.where(on, du, dV), jnp.where(on, dw, 0.0)])

    def report(self) -> dict[str, float]:
        return second_order_report(float(self.tau), float(self.k2))
