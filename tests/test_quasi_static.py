"""The quasi-static fixed-body rig (idm_jax.QuasiStatic) against an independent scipy
integration written from the physics, against eq. (6) in its slow limit, and the rule
that chooses it."""

import dataclasses

import jax
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import idm_jax as I
from idm_jax.effects import PiezoCreep
from idm_jax.io import Recording


@pytest.mark.parametrize("k_c", [0.0, 0.3])
def test_the_quasi_static_rig_matches_an_independent_integration(k_c):
    # a 2 Hz sine sampled at 2 kHz, replayed by linear interpolation: the scipy
    # reference integrates the same piecewise-linear command, segment by segment
    t = np.linspace(0.0, 1.0, 2001)
    V = 120.0 * np.sin(2 * np.pi * 2.0 * t)
    slope = np.diff(V) / np.diff(t)

    def V_of(tt):
        return np.interp(tt, t, V)

    def dV_of(tt):
        i = np.clip(np.searchsorted(t, tt, side="right") - 1, 0, t.size - 2)
        return slope[i]

    p = I.IDMParams(d33=2.2e-7, alpha=0.45, beta=1.3e-3, gamma=3e-4)
    ref = np.empty_like(t)
    ref[0] = 0.0
    # piecewise: restart scipy on every sample interval (its command is smooth there)
    y = np.zeros(2)
    for k in range(t.size - 1):

        def rhs(tt, yy, k=k):
            h, c = yy
            dv = slope[k]
            dh = p.alpha * p.d33 * dv - p.beta * abs(dv) * h - p.gamma * dv * abs(h)
            return [dh, (k_c * p.d33 * V_of(tt) - c) / 0.15]

        y = solve_ivp(rhs, (t[k], t[k + 1]), y, rtol=1e-12, atol=1e-18).y[:, -1]
        ref[k + 1] = p.d33 * V[k + 1] - y[0] + y[1]
    model = I.QuasiStatic(p, (PiezoCreep(k_c, 0.15),))
    tr = I.simulate_quasi_static(model, I.waveforms.sampled(t, V), ts=t)
    assert np.max(np.abs(np.asarray(tr.x) - ref)) < 1e-11 * 1e6  # 1e-5 um of ~50 um


def test_eq6_tends_to_the_quasi_static_rig_for_a_slow_drive():
    # physics limit: far below the PE's 6 kHz mode the inertia and damping vanish; the
    # error is of order (f / f_p)^2 of the stroke plus the damping lag c_p/k_p * dx/dt
    t = np.linspace(0.0, 0.2, 401)
    V = 100.0 * np.sin(2 * np.pi * 10.0 * t)
    w = I.waveforms.sampled(t, V)
    p = I.IDMParams(alpha=0.5, beta=0.005, gamma=0.002)
    for effects in ((), (PiezoCreep(0.1, 0.02),)):
        q = I.simulate_quasi_static(I.QuasiStatic(p, effects), w, ts=t)
        f = I.simulate_fixed_body(I.FixedBody(p, effects), w, ts=t)
        stroke = float(np.ptp(np.asarray(f.x)))
        assert np.max(np.abs(np.asarray(q.x) - np.asarray(f.x))) < 2e-4 * stroke


def test_the_quasi_static_rig_is_differentiable():
    t = np.linspace(0.0, 0.5, 501)
    V = 100.0 * np.sin(2 * np.pi * 2.0 * t)
    w = I.waveforms.sampled(t, V)

    def loss(alpha, tau_c):
        m = I.QuasiStatic(I.IDMParams(alpha=alpha), (PiezoCreep(0.2, tau_c),))
        return jax.numpy.sum(I.simulate_quasi_static(m, w, ts=t).x ** 2) * 1e12

    g = jax.grad(loss, argnums=(0, 1))(0.3, 0.05)
    for i, (x0, h) in enumerate(((0.3, 1e-5), (0.05, 1e-7))):
        args = [0.3, 0.05]
        args[i] = x0 + h
        up = float(loss(*args))
        args[i] = x0 - h
        down = float(loss(*args))
        fd = (up - down) / (2 * h)
        assert abs(float(g[i]) - fd) < 1e-5 * max(abs(fd), 1.0)


def _rec(t, V, **kw):
    return Recording(t=t, V=V, x=np.zeros_like(t), experiment="fixed_body", **kw)


def test_the_rig_form_follows_the_drive_bandwidth_and_the_pe_mode():
    p = I.IDMParams()
    assert 5e3 < I.pe_resonance(p) < 7e3
    t = np.linspace(0.0, 3.0, 3001)
    slow = _rec(t, 150.0 * np.sin(2 * np.pi * 1.0 * t))
    assert abs(I.drive_bandwidth(slow.t, slow.V) - 1.0) < 0.01
    assert I.rig_form(slow, p) == "quasi_static"
    # a drive switched on mid-cycle: one jump does not make it fast
    jump = _rec(t, np.where(t > 1.0, 150.0 * np.sin(2 * np.pi * t - 1.0), 0.0))
    assert I.rig_form(jump, p) == "quasi_static"
    # the paper's 3 ms ellipse at 100 kHz is dynamic; a stepping run always is
    tr = I.simulate_fixed_body(p, I.waveforms.ellipse(), 2, dt_save=1e-5)
    fast = _rec(np.asarray(tr.t), np.asarray(tr.V))
    assert I.rig_form(fast, p) == "dynamic"
    assert I.rig_form(dataclasses.replace(slow, experiment="stepping"), p) == "dynamic"
    # the recording's own choice wins; a stiffer, lighter PE moves the boundary
    assert I.rig_form(dataclasses.replace(slow, rig="dynamic"), p) == "dynamic"
    mid = _rec(t, 150.0 * np.sin(2 * np.pi * 100.0 * t))
    assert I.rig_form(mid, p) == "dynamic"
    assert I.rig_form(mid, p.replace(m_p=p.m_p / 100.0)) == "quasi_static"


def test_a_lag_too_short_for_the_grid_is_refused_not_returned():
    t = np.linspace(0.0, 1.0, 101)
    w = I.waveforms.sampled(t, 100.0 * np.sin(2 * np.pi * t))
    m = I.QuasiStatic(I.IDMParams(), (PiezoCreep(0.1, 1e-5),))
    with pytest.raises(I.SimulationError, match="time constant"):
        I.simulate_quasi_static(m, w, ts=t)
