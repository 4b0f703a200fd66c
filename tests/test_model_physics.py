"""Physical laws the simulated IDM must obey (docs/model.md): conservation, energy balance,
closed-form limits, rate independence of the Bouc-Wen state."""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax.numpy as jnp
import numpy as np
import pytest

import idm_jax as I
from idm_jax import waveforms as W

# Bouc-Wen values used below: the paper's literal ones (a fat, quickly saturating loop)
# and the scaled ones that `idm reproduce` chooses (a thin loop).
LITERAL = dict(alpha=10.0, beta=0.06, gamma=-0.06)
SCALED = dict(alpha=0.0625, beta=3.75e-4, gamma=-3.75e-4)
# The laws are checked to 1e-7 of their terms: diffrax's Tsit5 at 1e-8 (TSIT5_SOLVER), not
# the default's 1 nm budget. One static step budget: one compile for any T.
TIGHT = I.TSIT5_SOLVER
FIXED_CFG = dataclasses.replace(TIGHT, max_steps=40_000)


class EnergyLedger(I.AbstractEffect):
    """Quadrature states integrated by the same adaptive solve as the mechanics.

    ye = (W_pe, D_cp, W_f, J_f): work done by the PE on the masses, energy dissipated in
    the PE damper, work of friction on the main body, friction impulse. Integrating
    them as states (rather than by quadrature of saved samples) puts them under the
    solver's error control, steps them exactly onto the waveform's corners and needs
    no dense sampling of the 7 kHz ringing.
    """

    name: ClassVar[str] = "energy_ledger"
    n_states: ClassVar[int] = 4
    state_scale: ClassVar[tuple[float, ...]] = (1e-6, 1e-6, 1e-6, 1e-6)

    def state_rates(self, t, y, ye, V, dt, dV, p):
        x1, v1, x2, v2, h, z = (y[i] for i in range(6))
        dh = I.bouc_wen_rate(h, dV, p.alpha, p.beta, p.gamma, p.d33)
        u = p.d33 * V - h  # free stroke of the PE
        du = p.d33 * dV - dh
        F_pe = p.k_p * (u - (x1 - x2))  # the PE's spring force, pushing the masses apart
        zdot = I.leuven_bristle_rate(z, v1, p.sigma0, p.F_s, p.F_c, p.v_s, p.n)
        F_f = I.leuven_force(z, zdot, v1, p.sigma0, p.sigma1, p.sigma2)
        return jnp.stack(
            [
                F_pe * du,
                p.c_p * (v1 - v2) ** 2 * dt,
                v1 * F_f * dt,
                F_f * dt,
            ]
        )


@pytest.fixture(scope="module")
def ledger_run():
    """Two ellipse cycles, with hysteresis and friction, with the energy ledger."""

    def run(**overrides):
        params = I.IDMParams(**{**SCALED, **overrides})
        tr = I.simulate(
            I.IDM(params, effects=(EnergyLedger(),)), W.ellipse(), 2, n_per_cycle=150, config=TIGHT
        )
        return params, tr

    return run


def test_total_momentum_and_centre_of_mass_conserved_without_friction(ledger_run):
    # Friction off: sigma1 = sigma2 = 0 and a vanishing bristle stiffness, so
    # F_f = sigma0 z <= 1e-30 N/m * 1e-5 m. Then only internal forces act.
    p, tr = ledger_run(sigma0=1e-30, sigma1=0.0, sigma2=0.0)
    assert np.max(np.abs(tr.F_f)) < 1e-30
    P = p.m1 * tr.v1 + p.m2 * tr.v2
    P_scale = float(np.max(np.abs(p.m2 * tr.v2)))
    assert P_scale > 1e-5  # the weight really moves (~10 mm/s)
    assert float(np.max(np.abs(P))) < 1e-9 * P_scale
    X = p.m1 * tr.x1 + p.m2 * tr.x2
    assert float(np.max(np.abs(X))) < 1e-9 * float(np.max(np.abs(p.m2 * tr.x2)))
    # ... and without friction there is no stepping: x1 just oscillates about -m2 x2 / m1.
    np.testing.assert_allclose(tr.x1, -p.m2 / p.m1 * tr.x2, atol=1e-15)


def test_momentum_changes_by_the_friction_impulse(ledger_run):
    p, tr = ledger_run()
    P = np.asarray(p.m1 * tr.v1 + p.m2 * tr.v2)
    J = np.asarray(tr.extra[:, 3])
    assert np.max(np.abs(J)) > 1e-5  # friction matters here
    np.testing.assert_allclose(P, -J, atol=1e-9 * np.max(np.abs(J)))


@pytest.mark.parametrize("hysteresis", ["off", "scaled", "literal"])
def test_energy_balance_work_of_pe_is_kinetic_plus_elastic_plus_dissipated(ledger_run, hysteresis):
    bw = {"off": dict(alpha=0.0, beta=0.0, gamma=0.0), "scaled": SCALED, "literal": LITERAL}[
        hysteresis
    ]
    p, tr = ledger_run(**bw)
    W_pe, D_cp, W_f = (np.asarray(tr.extra[:, i]) for i in range(3))
    kinetic = 0.5 * p.m1 * tr.v1**2 + 0.5 * p.m2 * tr.v2**2
    u = p.d33 * tr.V - tr.h
    elastic = 0.5 * p.k_p * (tr.x1 - tr.x2 - u) ** 2
    rhs = np.asarray(kinetic + elastic) + D_cp + W_f
    scale = np.max(np.abs(W_pe))
    assert scale > 1e-7
    # Damping and friction really dissipate: both ledgers grow over the run.
    assert D_cp[-1] > 0 and W_f[-1] > 0
    np.testing.assert_allclose(W_pe, rhs, atol=1e-7 * scale)


def _ramp_response(t, p):
    """x_p(t) of m x'' + c x' + k x = k d33 t (unit voltage slope), from rest."""
    m, c, k, d33 = (float(getattr(p, n)) for n in ("m_p", "c_p", "k_p", "d33"))
    w = np.sqrt(k / m)
    zeta = c / (2 * np.sqrt(k * m))
    wd = w * np.sqrt(1 - zeta**2)
    A = c / k
    B = (zeta * w * A - 1.0) / wd
    tp = np.maximum(t, 0.0)
    x = tp - c / k + np.exp(-zeta * w * tp) * (A * np.cos(wd * tp) + B * np.sin(wd * tp))
    return d33 * np.where(t > 0, x, 0.0)


def test_fixed_body_rig_matches_closed_form_linear_response():
    # alpha = beta = gamma = 0: eq. (6) is a linear oscillator driven by k_p d33 V(t);
    # the triangle is a sum of ramps, so x_p is a sum of exact ramp responses.
    p = I.IDMParams(alpha=0.0, beta=0.0, gamma=0.0)
    V_max, T, t_r = 100.0, 3e-3, 5e-4
    ts = np.linspace(0.0, 2 * T, 401)
    tr = I.simulate_fixed_body(p, W.triangle(V_max=V_max, T=T, t_r=t_r), 2, ts=ts, config=FIXED_CFG)
    up, down = V_max / t_r, V_max / (T - t_r)
    x = sum(
        slope * _ramp_response(ts - t0, p)
        for k in range(2)
        for t0, slope in ((k * T, up + (down if k else 0.0)), (k * T + t_r, -up - down))
    )
    assert np.max(np.abs(x)) > 1e-5  # 12 um stroke
    np.testing.assert_allclose(tr.xp, x, atol=1e-12)  # 1 pm on a 12 um stroke
    np.testing.assert_allclose(tr.h, 0.0, atol=0.0)


def bouc_wen_exact(V_path, alpha, beta, gamma, d33, h0=0.0):
    """h along a piecewise-monotone voltage path, from the closed form of eq. (3).

    On a monotone stretch with a fixed sign of h, dh/dV = A - k h with A = alpha d33 and
    k = beta + gamma sgn(h) (V rising) or k = gamma sgn(h) - beta (V falling), so
    h(V) = A/k + (h0 - A/k) exp(-k (V - V0)) (or h0 + A (V - V0) when k = 0). A stretch
    where h crosses zero is split at the crossing.
    """
    A = alpha * d33
    out = [h0]
    h = h0
    for V0, V1 in zip(V_path[:-1], V_path[1:]):
        d = np.sign(V1 - V0)
        while d != 0 and V0 != V1:
            s = np.sign(h) if h != 0 else np.sign(A * d)
            k = beta + gamma * s if d > 0 else gamma * s - beta

            def h_at(V, V0=V0, h=h, k=k):
                if k == 0:
                    return h + A * (V - V0)
                return A / k + (h - A / k) * np.exp(-k * (V - V0))

            # crossing of h = 0 inside (V0, V1]?
            if k == 0:
                Vc = V0 - h / A if A != 0 else np.inf
            else:
                ratio = (-A / k) / (h - A / k) if h != A / k else -1.0
                Vc = V0 - np.log(ratio) / k if ratio > 0 else np.inf
            inside = h != 0 and np.isfinite(Vc) and (Vc - V0) * d > 0 and (V1 - Vc) * d > 0
            if inside:
                h, V0 = 0.0, Vc
                continue
            h, V0 = h_at(V1), V1
        out.append(h)
    return np.array(out)


@pytest.mark.parametrize("bw", [LITERAL, SCALED], ids=["literal", "scaled"])
def test_bouc_wen_state_matches_closed_form_on_ellipse_with_infinite_end_slope(bw):
    # Sample densely near the quarter ellipse's end (dV/dt -> -inf at t = T): h must be
    # finite and equal the closed form of the voltage path there.
    T = 3e-3
    near_end = T - np.array([1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9])
    turning = np.array([5e-4, T, T + 5e-4])  # the closed form is chained between samples
    ts = np.sort(np.concatenate([np.linspace(0, 2 * T, 386), near_end, T + near_end, turning]))
    p = I.IDMParams(**bw)
    tr = I.simulate_fixed_body(p, W.ellipse(), 2, ts=ts, config=FIXED_CFG)
    V, h = np.asarray(tr.V), np.asarray(tr.h)
    assert np.all(np.isfinite(h)) and np.all(np.isfinite(np.asarray(tr.xp)))
    exact = bouc_wen_exact(V, *(float(getattr(p, n)) for n in ("alpha", "beta", "gamma", "d33")))
    # within 1 pm (the solver's absolute tolerance on h is 1e-14 m per step), or 1e-7 of
    # the loop's size for the literal, 100x larger loop
    np.testing.assert_allclose(h, exact, rtol=0, atol=1e-12 + 1e-7 * np.max(np.abs(exact)))
    # With beta + gamma = 0 the first rise from h = 0 is linear: h = alpha d33 V.
    rise = ts <= 5e-4
    np.testing.assert_allclose(h[rise], float(p.alpha * p.d33) * V[rise], rtol=1e-9, atol=1e-18)
    # The loop is open: on the way down h differs from h on the way up at 50 V.
    fall = (ts >= 5e-4) & (ts <= T)
    h_up = np.interp(50.0, V[rise], h[rise])
    h_down = np.interp(50.0, V[fall][::-1], h[fall][::-1])
    assert abs(h_down - h_up) > 0.01 * np.max(np.abs(h))


def test_bouc_wen_state_is_rate_independent_under_monotone_retiming():
    # The same voltage path, 0 -> 80 -> 20 -> 100 -> -60 -> 40 -> 0 V, played on two
    # different monotone time grids: h at the knots must agree (it depends on the path).
    V = np.array([0.0, 80.0, 20.0, 100.0, -60.0, 40.0, 0.0])
    t_a = np.array([0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0]) * 1e-3
    t_b = np.array([0.0, 0.1, 1.5, 1.7, 4.5, 4.6, 7.0]) * 1e-3  # a different rate on each leg
    p = I.IDMParams(**LITERAL)
    h = []
    for t in (t_a, t_b):
        tr = I.simulate_fixed_body(p, W.Sampled(t, V), 1, ts=t, config=FIXED_CFG)
        h.append(np.asarray(tr.h))
    exact = bouc_wen_exact(V, 10.0, 0.06, -0.06, float(p.d33))
    assert np.ptp(exact) > 1e-5
    np.testing.assert_allclose(h[0], exact, atol=1e-8 * np.max(np.abs(exact)))
    np.testing.assert_allclose(h[1], h[0], atol=1e-8 * np.max(np.abs(exact)))


def test_bouc_wen_state_equal_for_ellipse_triangle_and_slower_period():
    # Ellipse, triangle, p = 3 superellipse and a 6 ms ellipse all run 0 -> 100 -> 0 V
    # monotonically each half period: the same path, so the same h at the corners.
    p = I.IDMParams(**LITERAL)
    hs = []
    for w in (W.ellipse(), W.triangle(), W.superellipse(p=3.0), W.ellipse(T=6e-3)):
        T, t_r = float(w.T), float(w.t_r)
        corners = np.array([0.0, t_r, T, T + t_r, 2 * T])
        # the same number of save times for every drive: one compile
        ts = np.sort(np.concatenate([corners, np.linspace(0, 2 * T, 395)]))
        tr = I.simulate_fixed_body(p, w, 2, ts=ts, config=FIXED_CFG)
        hs.append(np.asarray(tr.h)[np.searchsorted(ts, corners)])
    assert np.ptp(hs[0]) > 1e-5
    for h in hs[1:]:  # to 1e-6 of the loop (~0.1 nm on a 124 um literal loop)
        np.testing.assert_allclose(h, hs[0], rtol=0, atol=1e-6 * np.max(np.abs(hs[0])))


@pytest.fixture(scope="module")
def steady_steps():
    def step(key):
        shape, direction = key
        w = {"ellipse": W.ellipse, "triangle": W.triangle}[shape](direction=direction)
        tr = I.simulate(
            I.IDMParams(alpha=0.0, beta=0.0, gamma=0.0), w, 6, n_per_cycle=1, config=TIGHT
        )
        return float(np.mean(np.diff(np.asarray(tr.x1))[-3:]))

    return step


@pytest.mark.parametrize("shape", ["ellipse", "triangle"])
def test_backward_voltage_mirror_steps_back_by_the_forward_amount(steady_steps, shape):
    # Without hysteresis the mechanics are odd in the dynamic part of F_p, and the
    # mirror V_b = V_max - V_f(t + t_r) flips it: the steady step reverses exactly.
    fwd = steady_steps((shape, "forward"))
    bwd = steady_steps((shape, "backward"))
    assert fwd > 0.1e-6  # docs/model.md: ellipse ~ +0.42 um, triangle ~ +0.19 um per cycle
    np.testing.assert_allclose(bwd, -fwd, rtol=1e-4)


def test_ellipse_steps_further_than_triangle_per_cycle(steady_steps):
    # The paper's claim (Fig. 9b) in the model without hysteresis: about 2.2 times.
    e, t = steady_steps(("ellipse", "forward")), steady_steps(("triangle", "forward"))
    assert 0.40e-6 < e < 0.44e-6 and 0.17e-6 < t < 0.20e-6
    assert e > 2.0 * t


def test_time_reversed_ellipse_still_steps_forward():
    # docs/model.md: time reversal V_f(T - t) is not a backward drive for the ellipse.
    T, n = 3e-3, 601
    t = np.linspace(0.0, T, n)
    w = W.ellipse()
    V_rev = np.array(w.voltage(T - t))
    V_rev[0] = V_rev[-1] = 0.0
    tr = I.simulate(
        I.IDMParams(alpha=0.0), W.Sampled(t, V_rev, periodic=True), 6, n_per_cycle=1, config=TIGHT
    )
    step = float(np.mean(np.diff(np.asarray(tr.x1))[-3:]))
    assert step > 0.05e-6
