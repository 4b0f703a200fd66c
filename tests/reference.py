"""An independent integration of the model's equations (docs/model.md) with scipy (for the tests).

Written from docs/model.md alone, sharing no code with idm_jax: plain numpy right-hand
sides, scipy's Radau at tight tolerances, one solve per waveform segment. On the
quarter ellipse the independent variable is theta with t = t_r + a sin(theta),
V = V_max cos(theta) (a different regularisation from idm_jax's phase time), so the
infinite end slope is integrated exactly.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

DEFAULTS = dict(
    c_p=25.0,
    d33=1.24e-7,
    k_p=2.77e7,
    m1=175.75e-3,
    m2=15e-3,
    m_p=19.25e-3,
    n=1.0,
    mu_s=0.55,
    mu_k=0.45,
    N=1.871,
    sigma0=1e6,
    v_s=1e-3,
    sigma1=300.0,
    sigma2=1.0,
    alpha=10.0,
    beta=0.06,
    gamma=-0.06,
)


def rhs_stepping(y, V, dVdt, P, dt=1.0):
    """dy per unit of the integration variable, for dt/dvar = dt and dV/dvar = dVdt."""
    x1, v1, x2, v2, h, z = y
    Fs, Fc = P["mu_s"] * P["N"], P["mu_k"] * P["N"]
    g = Fc + (Fs - Fc) * np.exp(-((abs(v1) / P["v_s"]) ** 2))
    Fh = P["sigma0"] * z
    zdot = v1 - abs(v1) * np.sign(Fh) * abs(Fh / g) ** P["n"]
    Ff = Fh + P["sigma1"] * zdot + P["sigma2"] * v1
    Fp = P["k_p"] * P["d33"] * V
    inner = -P["c_p"] * (v1 - v2) - P["k_p"] * (x1 - x2) + (Fp - P["k_p"] * h)
    a1 = (inner - Ff) / P["m1"]
    a2 = -inner / P["m2"]
    dh = P["alpha"] * P["d33"] * dVdt - P["beta"] * abs(dVdt) * h - P["gamma"] * dVdt * abs(h)
    return np.array([v1 * dt, a1 * dt, v2 * dt, a2 * dt, dh, zdot * dt])


def rhs_fixed(y, V, dVdt, P, dt=1.0):
    xp, vp, h = y
    Fp = P["k_p"] * P["d33"] * V
    ap = (Fp - P["k_p"] * h - P["c_p"] * vp - P["k_p"] * xp) / P["m_p"]
    dh = P["alpha"] * P["d33"] * dVdt - P["beta"] * abs(dVdt) * h - P["gamma"] * dVdt * abs(h)
    return np.array([vp * dt, ap * dt, dh])


def _segments(shape, direction, V_max, T, t_r):
    """One period as segments: (duration, kind, V0, V1) with kind 'lin' or 'ell'."""
    a = T - t_r
    if direction == "forward":
        return [("lin", t_r, 0.0, V_max), (shape, a, V_max, 0.0)]
    return [("mirror_" + shape, a, 0.0, V_max), ("lin", t_r, V_max, 0.0)]


def integrate(
    shape="ellipse",
    direction="forward",
    cycles=10,
    V_max=100.0,
    T=3e-3,
    t_r=5e-4,
    fixed_body=False,
    rtol=1e-11,
    atol_scale=1e-12,
    method="Radau",
    **overrides,
):
    """Final state and x at every period boundary: returns (t_k, y_k) at t = k T.

    `method` is any scipy ``solve_ivp`` method: Radau (the default, implicit) or, about
    20x faster here and as accurate at rtol = 1e-11, DOP853 (explicit, 8th order).
    """
    P = {**DEFAULTS, **overrides}
    rhs = rhs_fixed if fixed_body else rhs_stepping
    n = 3 if fixed_body else 6
    scale = np.array([1e-6, 1e-3, 1e-6][:n] if fixed_body else [1e-6, 1e-3, 1e-6, 1e-3, 1e-6, 1e-6])
    y = np.zeros(n)
    out_t, out_y = [0.0], [y.copy()]
    for k in range(cycles):
        t0 = k * T
        for kind, dur, V0, V1 in _segments(shape, direction, V_max, T, t_r):
            if kind == "lin" or kind.endswith("triangle"):
                slope = (V1 - V0) / dur

                def f(t, u, t0=t0, V0=V0, slope=slope):
                    V = V0 + slope * (t - t0)
                    return rhs(u * scale, V, slope, P) / scale

                sol = solve_ivp(
                    f,
                    (t0, t0 + dur),
                    y / scale,
                    method=method,
                    rtol=rtol,
                    atol=atol_scale / 1e-6 * 1e-6,
                )
            else:  # quarter ellipse, in theta
                mirror = kind.startswith("mirror")

                def f(th, u, mirror=mirror, dur=dur):
                    dt = dur * np.cos(th)
                    if mirror:  # V = V_max (1 - cos th), t = t0 + a sin th
                        V, dV = V_max * (1 - np.cos(th)), V_max * np.sin(th)
                    else:
                        V, dV = V_max * np.cos(th), -V_max * np.sin(th)
                    return rhs(u * scale, V, dV, P, dt=dt) / scale

                sol = solve_ivp(
                    f,
                    (0.0, np.pi / 2),
                    y / scale,
                    method=method,
                    rtol=rtol,
                    atol=atol_scale / 1e-6 * 1e-6,
                )
            assert sol.success, sol.message
            y = sol.y[:, -1] * scale
            t0 += dur
        out_t.append((k + 1) * T)
        out_y.append(y.copy())
    return np.array(out_t), np.array(out_y)
