"""The diagnosis exam's generator (tests/independent_effects.py) against physics it must
obey: no effect is the plain independent device, closed-form limits of its effects, and
its strength calibration."""

import math

import independent as I0
import independent_effects as X
import numpy as np
import pytest
from reference import DEFAULTS

P = {**DEFAULTS, **I0.draw_device(np.random.default_rng(5))}
T, V = I0.command("ellipse", "forward", 100.0, 2, 50e3)


@pytest.fixture(scope="module")
def clean():
    return X.respond(T, V, "stepping", P, {})


def test_without_effects_it_is_the_independent_device(clean):
    ref = I0.respond(T, V, "stepping", P)
    assert np.max(np.abs(clean - ref)) < 1e-10


def test_sensor_gain_is_exactly_the_formula(clean):
    e, c = 0.01, 3e-9
    x = X.respond(T, V, "stepping", P, {"sensor_gain": {"e": e, "c": c}})
    np.testing.assert_allclose(x, clean * (1 + e) + c * (clean / 10e-6) ** 3, atol=1e-15)


def test_amplifier_and_sensor_follow_their_step_responses():
    # a rig held at 50 V from t = 0: the PE voltage is 50 (1 - exp(-t/tau)); with a
    # damped PE (c_p = 500 N s/m: damping ratio 0.34) the rig is quasi-static once its
    # ring has decayed, so x_p follows the voltage's lag (no hysteresis: alpha = 0)
    Pq = {**P, "alpha": 0.0, "c_p": 500.0}
    t = np.arange(0, 3e-3, 5e-5)
    Vc = np.full(t.size, 50.0)
    f_a = 500.0  # far below the PE's 6 kHz mode
    x = X.respond(t, Vc, "fixed_body", Pq, {"amplifier_bandwidth": {"f_a": f_a, "zeta": None}})
    tau = 1 / (2 * math.pi * f_a)
    # the command is held from the first sample on: V(t) = 50 (1 - exp(-(t - t0)/tau))
    expect = Pq["d33"] * 50 * (1 - np.exp(-(t - t[0]) / tau))
    late = t > 3e-4
    assert np.max(np.abs(x[late] - expect[late])) < 0.02 * Pq["d33"] * 50
    # and a two-pole sensor of cut-off f_c, critically damped, on that (slow) rig
    f_c = 400.0
    xs = X.respond(t, Vc, "fixed_body", Pq, {"sensor_lowpass": {"f_c": f_c}})
    x0 = X.respond(t, Vc, "fixed_body", Pq, {})
    w = 2 * math.pi * f_c
    step = Pq["d33"] * 50 * (1 - (1 + w * t) * np.exp(-w * t))
    assert np.max(np.abs(xs[late] - step[late])) < 0.03 * Pq["d33"] * 50
    # without either, the held PE settles at d33 V once its ring (decay time 1/(zeta w),
    # about 80 us) has gone
    settled = t > 8e-4
    assert np.max(np.abs(x0[settled] - Pq["d33"] * 50)) < 0.01 * Pq["d33"] * 50


@pytest.mark.parametrize(
    "effect, seed",
    [("external_force", 3), ("amplifier_bandwidth", 11), ("mount_compliance", 11)],
)
def test_visibility_sets_the_strength(tmp_path, effect, seed):
    # a force scaled by the strength, a bandwidth divided by it, a resonance of the mount
    vis = 8.0
    truth = X.make(tmp_path / "c", effect, seed, visibility=vis)
    assert truth["effects"][effect] != X.UNIT[effect]
    assert truth["shown"][effect] == pytest.approx(vis, rel=0.15)
    # the effect alone changes the clean recordings by vis x the noise floor, +-15 %
    Pd = {**DEFAULTS, **truth["device"]}
    diffs = []
    for name, shape, direction, V_max, cycles, experiment in X.PLAN_EXAM:
        t, Vc = I0.command(shape, direction, V_max, cycles, 50e3)
        a = X.respond(t, Vc, experiment, Pd, truth["effects"])
        b = X.respond(t, Vc, experiment, Pd, {})
        diffs.append(a - b)
    rms = float(np.sqrt(np.mean(np.concatenate(diffs) ** 2)))
    assert rms / truth["noise"] == pytest.approx(vis, rel=0.15)
