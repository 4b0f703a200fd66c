"""The drive waveforms (docs/model.md): shapes, the backward voltage mirror, phase time,
validation."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import idm_jax as I
from idm_jax import waveforms as W

T, TR, VMAX = 3e-3, 5e-4, 100.0


@eqx.filter_jit
def volt(w, t):
    """w.voltage(t), jitted (eager dispatch of the vectorised drive is slow)."""
    return w.voltage(t)


@eqx.filter_jit
def drives(w, tau):
    return jax.vmap(w.drive)(tau)


def test_default_drives_are_the_papers_forward_drive():
    for w in (W.ellipse(), W.triangle(), W.superellipse()):
        assert (float(w.V_max), float(w.T), float(w.t_r), w.direction) == (VMAX, T, TR, "forward")
    assert float(W.ellipse().p) == 2.0 and float(W.triangle().p) == 1.0
    assert float(W.superellipse().p) == 2.0


@pytest.mark.parametrize("p", [1.0, 2.0, 3.0, 0.7])
def test_forward_superellipse_closed_form(p):
    w = W.superellipse(p=p)
    t = np.linspace(0.0, T, 2001)[:-1]
    V = np.asarray(volt(w, t))
    s = np.clip((t - TR) / (T - TR), 0, 1)
    expected = np.where(t < TR, VMAX * t / TR, VMAX * (1 - s**p) ** (1 / p))
    np.testing.assert_allclose(V, expected, rtol=0, atol=1e-9)


def test_ellipse_is_the_quarter_ellipse_centred_at_t_r():
    # (t - t_r)^2 / a^2 + V^2 / b^2 = 1 on the slow part (Fig. 8a)
    w = W.ellipse()
    t = np.linspace(TR, T, 501)[:-1]
    V = np.asarray(volt(w, t))
    np.testing.assert_allclose(((t - TR) / (T - TR)) ** 2 + (V / VMAX) ** 2, 1.0, atol=1e-12)


@pytest.mark.parametrize("p", [1.0, 2.0, 3.0, 0.7])
def test_backward_is_the_voltage_mirror_not_the_time_reversal(p):
    fwd, bwd = W.superellipse(p=p), W.superellipse(p=p, direction="backward")
    t = np.linspace(0.0, 3 * T, 3001)
    np.testing.assert_allclose(
        volt(bwd, t), VMAX - np.asarray(volt(fwd, t + TR)), rtol=0, atol=1e-8
    )
    assert float(volt(bwd, 0.0)) == pytest.approx(0.0, abs=1e-12)
    if p != 1.0:  # for the triangle the mirror and the time reversal coincide
        rev = np.asarray(volt(fwd, (T - t[:1000]) % T))
        assert np.max(np.abs(np.asarray(volt(bwd, t[:1000])) - rev)) > 10.0


@pytest.mark.parametrize("direction", ["forward", "backward"])
@pytest.mark.parametrize("p", [1.0, 2.0, 0.7])
def test_phase_time_maps_back_and_its_rates_match_the_voltage_slope(direction, p):
    w = W.superellipse(p=p, direction=direction)
    t = np.concatenate([np.linspace(0.0, 2 * T, 997), [T - 1e-9, T + TR + 1e-9]])
    tau = w.tau_of_t(t)
    d = drives(w, tau)
    np.testing.assert_allclose(d.t, t, rtol=0, atol=1e-15)  # t(tau(t)) = t
    assert np.all(np.isfinite(np.asarray(d.dV))) and np.all(np.asarray(d.dt) >= 0)
    # dV/dtau = (dV/dt)(dt/dtau): check against the derivative of V(t(tau)) by autodiff
    dV_ad, dt_ad = eqx.filter_jit(
        lambda w, tau: (
            jax.vmap(jax.grad(lambda x: w.drive(x).V))(tau),
            jax.vmap(jax.grad(lambda x: w.drive(x).t))(tau),
        )
    )(w, tau)
    # (away from the corners, where the derivative is one-sided and either side is right)
    corners = np.asarray(w.corners(2))
    off = np.min(np.abs(np.asarray(tau)[:, None] - corners[None, :]), axis=1) > 1e-9
    assert off.sum() > 990
    np.testing.assert_allclose(np.asarray(d.dV)[off], np.asarray(dV_ad)[off], rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(np.asarray(d.dt)[off], np.asarray(dt_ad)[off], rtol=1e-9, atol=1e-12)
    # and finite dV/dtau everywhere, even where dV/dt is infinite (ellipse's end)
    assert float(np.max(np.abs(np.asarray(d.dV)))) < 1e8


def test_ellipse_end_slope_is_infinite_in_time_but_finite_in_phase():
    w = W.ellipse()
    eps = np.array([1e-6, 1e-8, 1e-10])
    V = np.asarray(volt(w, T - eps))
    slope = V / eps  # V falls to 0 like sqrt(2 eps / a) b: slope ~ eps^-1/2
    assert np.all(np.diff(slope) > 0) and slope[-1] > 1e8
    d = drives(w, w.tau_of_t(jnp.array([T - 1e-10, T - 1e-14])))
    assert np.all(np.isfinite(np.asarray(d.dV))) and np.all(np.isfinite(np.asarray(d.V)))


def test_corners_are_the_kinks_of_the_drive():
    # the solver's corners (in phase time) land on the physical kinks of V(t)
    w = W.ellipse()
    t = drives(w, w.corners(2)).t
    np.testing.assert_allclose(t, [0, TR, T, T + TR, 2 * T], atol=1e-15)
    wb = W.ellipse(direction="backward")
    np.testing.assert_allclose(drives(wb, wb.corners(1)).t, [0, T - TR, T], atol=1e-15)


def test_sampled_periodic_repeats_and_interpolates_linearly():
    t = np.array([0.0, 1e-3, 3e-3])
    V = np.array([0.0, 50.0, 0.0])
    w = W.Sampled(t, V, periodic=True)
    np.testing.assert_allclose(
        volt(w, np.array([0.5e-3, 3.5e-3, 5e-3, 7.0e-3])), [25.0, 25.0, 25.0, 50.0], atol=1e-9
    )
    assert float(w.duration(4)) == pytest.approx(12e-3)


def test_waveform_amplitude_period_rise_are_differentiable():
    f = lambda v, tr: W.ellipse(V_max=v, t_r=tr).voltage(1e-3)  # noqa: E731
    gv, gtr = jax.jit(jax.grad(f, argnums=(0, 1)))(100.0, 5e-4)
    s = (1e-3 - 5e-4) / 2.5e-3
    assert float(gv) == pytest.approx(np.sqrt(1 - s**2), rel=1e-9)
    # dV/dt_r at fixed t on the ellipse: V = Vmax sqrt(1 - s^2), s = (t - t_r)/(T - t_r)
    ds = (-(T - 5e-4) + (1e-3 - 5e-4)) / (T - 5e-4) ** 2
    assert float(gtr) == pytest.approx(100.0 * (-s / np.sqrt(1 - s**2)) * ds, rel=1e-6)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(t_r=3e-3), "t_r"),
        (dict(t_r=4e-3), "t_r"),
        (dict(t_r=0.0), "t_r"),
        (dict(V_max=250.0), "amplifier"),
        (dict(V_max=-201.0), "amplifier"),
        (dict(T=-1.0), "period"),
        (dict(direction="sideways"), "direction"),
    ],
)
def test_bad_waveform_parameters_raise_waveform_error(kwargs, match):
    with pytest.raises(I.WaveformError, match=match):
        W.ellipse(**kwargs)


def test_bad_sampled_waveforms_raise_waveform_error():
    with pytest.raises(I.WaveformError, match="increasing"):
        W.Sampled([0.0, 1.0, 1.0], [0.0, 1.0, 2.0])
    with pytest.raises(I.WaveformError, match="amplifier"):
        W.Sampled([0.0, 1.0], [0.0, 300.0])
    with pytest.raises(I.WaveformError, match="NaN"):
        W.Sampled([0.0, 1.0], [0.0, np.nan])
    with pytest.raises(I.WaveformError):
        W.Sampled([0.0], [0.0])
    # WaveformError is a ParameterError: one except clause catches both
    assert issubclass(I.WaveformError, I.ParameterError)
    assert jnp.asarray(0.0).dtype == jnp.float64
