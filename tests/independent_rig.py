"""Slow fixed-body records made without idm_jax: scipy integrations of a Bouc-Wen PE
with effects written from their physics, and coloured sensor noise."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from idm_jax.io import Recording


def creeping_pe(
    *,
    T=6.0,
    n=1201,
    f=1.0,
    V_amp=140.0,
    d33=2.1e-7,
    alpha=0.4,
    beta=1.5e-3,
    gamma=3e-4,
    kappa=0.1,
    tau=0.25,
    noise=5e-9,
    ar=0.7,
    offset=3e-7,
    seed=0,
    name="slow.csv",
) -> Recording:
    r"""A 1 Hz record (drive faded in over 0.5 s) of a PE whose *strain* creeps: a
    Kelvin-Voigt element in series that relaxes towards `kappa` times the
    instantaneous free stroke $u = d_{33}V - h$ (hysteresis included),
    $\tau \dot c = \kappa u - c$, $x = u + c$ + offset + AR(1) noise of rms `noise`."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, T, n)
    V = V_amp * np.sin(2 * np.pi * f * t) * np.minimum(t / 0.5, 1.0)

    def Vf(s):
        return np.interp(s, t, V)

    def rhs(s, y):
        dv = (Vf(s + 1e-6) - Vf(s - 1e-6)) / 2e-6
        h, c = y
        u = d33 * Vf(s) - h
        return [alpha * d33 * dv - beta * abs(dv) * h - gamma * dv * abs(h), (kappa * u - c) / tau]

    y = solve_ivp(rhs, (0, T), [0.0, 0.0], t_eval=t, rtol=1e-10, atol=1e-16, max_step=2e-3).y
    u = d33 * V - y[0]
    e = np.zeros(n)
    w = rng.normal(0.0, noise * np.sqrt(1 - ar**2), n)
    for i in range(1, n):
        e[i] = ar * e[i - 1] + w[i]
    return Recording(t=t, V=V, x=u + y[1] + offset + e, name=name, experiment="fixed_body")
