"""The held (zero-order-hold) drive against an exactly held staircase integrated by scipy."""

import numpy as np
import pytest
from independent import DEFAULTS, command, respond

import idm_jax as I
from idm_jax import waveforms as W

P = {**DEFAULTS, "alpha": 0.3, "beta": 1e-3, "gamma": 2e-4}


def _params():
    return I.IDMParams(**{k: v for k, v in P.items() if k in I.PARAMETER_TABLE})


@pytest.mark.parametrize("shape", ["ellipse", "triangle"])
def test_held_drive_matches_an_exact_zero_order_hold_on_the_fixed_body(shape):
    t, V = command(shape, "forward", 100.0, 2, 100e3)
    x_ref = respond(t, V, "fixed_body", P)
    tr = I.simulate_fixed_body(_params(), W.held(t, V), 1, ts=t)
    err = np.asarray(tr.xp) - x_ref
    assert np.ptp(x_ref) > 5e-6  # the PE really moves
    assert np.max(np.abs(err)) < 0.5e-9
    # ... where linear interpolation of the same samples is off by the half-sample delay
    lin = I.simulate_fixed_body(_params(), W.sampled(t, V), 1, ts=t)
    assert np.max(np.abs(np.asarray(lin.xp) - x_ref)) > 50e-9


def test_held_drive_matches_an_exact_zero_order_hold_while_stepping():
    t, V = command("ellipse", "backward", 100.0, 3, 100e3)
    x_ref = respond(t, V, "stepping", P)
    tr = I.simulate(_params(), W.held(t, V), 1, ts=t)
    assert abs(x_ref[-1]) > 0.5e-6  # the body has stepped
    assert np.max(np.abs(np.asarray(tr.x1) - x_ref)) < 1e-9


def test_non_uniform_sample_times_give_the_same_staircase_as_a_table():
    t, V = command("triangle", "forward", 60.0, 1, 50e3)
    h = W.held(t, V)
    t2 = t.copy()
    t2[5:] += 1e-7  # no longer uniform: a table of knots
    g = W.held(t2, V)
    assert isinstance(h, W.Held) and isinstance(g, W.Sampled)
    probe = np.array([t[3] + 3e-6, t[7] + 3e-6, t[20] - 4e-6])  # off the edges
    np.testing.assert_allclose(
        np.asarray(h.voltage(probe)), np.asarray(g.voltage(probe)), atol=1e-9
    )
    np.testing.assert_allclose(np.asarray(h.voltage(probe)), [V[3], V[7], V[19]], atol=1e-9)


def test_held_rejects_bad_samples():
    with pytest.raises(I.WaveformError, match="strictly increasing"):
        W.held([0.0, 1e-5, 1e-5], [0.0, 1.0, 2.0])
    with pytest.raises(I.WaveformError, match="edge"):
        W.held([0.0, 1e-5, 2e-5], [0.0, 1.0, 2.0], edge=1.5)
