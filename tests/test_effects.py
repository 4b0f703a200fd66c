"""The effects library: each effect at its null value is the paper's model; effects
compose; each does the physics its docstring says."""

import jax.numpy as jnp
import numpy as np
import pytest

import idm_jax as I
from idm_jax import effects as E, waveforms as W
from idm_jax._vector_field import idm_rates
from idm_jax.waveforms import Drive

P = I.IDMParams(alpha=0.4)
RNG = np.random.default_rng(0)


def _random_core(rng):
    scale = np.array([1e-6, 1e-3, 1e-6, 1e-3, 1e-6, 1e-7])
    return jnp.asarray(rng.standard_normal(6) * scale)


def _null_state(eff, core, V):
    """The effect's own state consistent with its null value (what it tracks)."""
    if eff.name == "amplifier_bandwidth":
        return jnp.asarray([V, 0.0])
    if eff.name == "sensor_lowpass":
        return jnp.asarray([core[0], 0.0])
    return jnp.zeros(eff.n_states)


def test_vocabulary_is_data_md():
    assert E.VOCABULARY == (
        "amplifier_bandwidth",
        "piezo_creep",
        "external_force",
        "preload_spring",
        "friction_position_dependence",
        "normal_force_modulation",
        "mount_compliance",
        "rate_dependent_hysteresis",
        "sensor_lowpass",
        "sensor_gain",
    )
    for name, cls in E.EFFECTS.items():
        assert cls.name == name
        assert issubclass(cls, I.AbstractEffect)
        assert set(cls.probe) <= set(cls.param_info)
        assert cls.__doc__ and cls.__module__.endswith(name)
        assert len(cls.state_scale) == cls.n_states


@pytest.mark.parametrize("name", E.VOCABULARY)
def test_effect_at_null_value_gives_the_papers_rates_and_reading(name):
    """At its null value (the constructor's default) the effect changes neither the
    increment of the core state nor the sensor reading, at random states and drives."""
    null = E.null_effect(name)
    rng = np.random.default_rng(abs(hash(name)) % 2**32)
    for _ in range(5):
        core = _random_core(rng)
        V, dt, dV = rng.uniform(0, 100), rng.uniform(0.1, 2.0), rng.normal() * 1e5
        d = Drive(jnp.asarray(1e-3), jnp.asarray(dt), jnp.asarray(V), jnp.asarray(dV))
        ye = _null_state(null, core, V)
        y = jnp.concatenate([core, ye])
        ref = I.IDM(P).rates(0.0, core, d)
        got = I.IDM(P, [null]).rates(0.0, y, d)
        np.testing.assert_allclose(got[:6], ref, rtol=1e-14, atol=0)
        assert float(I.IDM(P, [null]).measure(0.0, y)) == float(core[0])
        if null.acts_on_fixed_body:
            fb = core[:3]
            yf = jnp.concatenate([fb, _null_state(null, fb, V)])
            ref_f = I.FixedBody(P).rates(0.0, fb, d)
            got_f = I.FixedBody(P, [null]).rates(0.0, yf, d)
            np.testing.assert_allclose(got_f[:3], ref_f, rtol=1e-14, atol=0)


def test_the_model_without_effects_is_bit_identical_to_the_vector_field():
    core = _random_core(RNG)
    d = Drive(jnp.asarray(1e-3), jnp.asarray(1.0), jnp.asarray(50.0), jnp.asarray(2e5))
    a = I.IDM(P).rates(0.0, core, d)
    b = idm_rates(core, 50.0, 1.0, 2e5, P)
    assert np.array_equal(np.asarray(a), np.asarray(b))


@pytest.fixture(scope="module")
def baseline_runs():
    ts = np.linspace(0, 6e-3, 301)
    w = W.ellipse()
    # Tsit5 at 1e-8: tight enough that moved steps change x by far less than 0.01 nm
    cfg = I.TSIT5_SOLVER
    return (
        ts,
        w,
        I.simulate(P, w, 2, ts=ts, config=cfg),
        I.simulate_fixed_body(P, w, 2, ts=ts, config=cfg),
    )


def test_all_ten_null_effects_composed_simulate_the_papers_model(baseline_runs):
    """Simulated: the model with all ten effects at null values equals the paper's model
    to within 0.01 nm (the extra states only move the solver's steps)."""
    ts, w, ref, ref_f = baseline_runs
    model = I.IDM(P, [E.null_effect(n) for n in E.VOCABULARY])
    tr = I.simulate(model, w, 2, ts=ts, config=I.TSIT5_SOLVER)
    assert np.max(np.abs(np.asarray(tr.x) - np.asarray(ref.x))) < 1e-11
    trf = I.simulate_fixed_body(model, w, 2, ts=ts, config=I.TSIT5_SOLVER)
    assert np.max(np.abs(np.asarray(trf.x) - np.asarray(ref_f.xp))) < 1e-11


def test_effects_compose_a_force_and_a_sensor_gain(baseline_runs):
    """A sensor gain only rescales what is read: force + gain = (1 + g) x (force alone)."""
    ts, w, _, _ = baseline_runs
    f_only = I.simulate(I.IDM(P, [E.ExternalForce(0.05)]), w, 2, ts=ts)
    both = I.simulate(I.IDM(P, [E.ExternalForce(0.05), E.SensorGain(g=0.03)]), w, 2, ts=ts)
    np.testing.assert_allclose(np.asarray(both.x), 1.03 * np.asarray(f_only.x1), atol=2e-11)
    np.testing.assert_allclose(np.asarray(both.x1), np.asarray(f_only.x1), atol=2e-11)
    # and a forward force makes the forward step longer
    assert float(f_only.x1[-1]) > float(baseline_runs[2].x1[-1]) + 5e-8


def test_external_force_and_preload_spring_add_their_forces():
    core = _random_core(RNG)
    d = Drive(jnp.asarray(0.0), jnp.asarray(1e-3), jnp.asarray(10.0), jnp.asarray(0.0))
    ref = I.IDM(P).rates(0.0, core, d)
    got = I.IDM(P, [E.ExternalForce(0.1), E.PreloadSpring(4e3)]).rates(0.0, core, d)
    expected = (0.1 - 4e3 * core[0]) / P.m1 * 1e-3
    np.testing.assert_allclose(got[1] - ref[1], expected, rtol=1e-9)
    np.testing.assert_allclose(got[3], ref[3], rtol=1e-14)  # the weight feels nothing


def test_friction_modulations_scale_the_normal_load():
    y = jnp.asarray([1e-5, 0.0, 0.0, 0.0, 0.0, 0.0])  # x1 = L_ref
    p = E.FrictionPositionDependence(0.2, -0.1).modify_params(0.0, y, None, 0.0, P)
    np.testing.assert_allclose(float(p.N), float(P.N) * 1.1, rtol=1e-14)
    np.testing.assert_allclose(float(p.F_s), float(P.F_s) * 1.1, rtol=1e-14)
    # normal force modulation: N + kappa * (force of the PE on the body)
    y = jnp.asarray([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    V = 50.0
    p = E.NormalForceModulation(0.1).modify_params(0.0, y, None, V, P)
    F_pe = float(P.k_p * P.d33 * V)
    np.testing.assert_allclose(float(p.N), float(P.N) + 0.1 * F_pe, rtol=1e-12)
    p = E.NormalForceModulation(-10.0).modify_params(0.0, y, None, V, P)
    assert float(p.N) > 0  # never a negative normal load


def test_mount_compliance_conserves_momentum_up_to_the_mount_spring():
    """Friction is internal between body and track: d/dt(m1 v1 + m2 v2 + m_t v_t) is the
    mount's spring and damper force alone."""
    eff = E.MountCompliance(C=2e-7, m_t=0.3, zeta=0.1)
    core = _random_core(RNG).at[1].set(3e-3)
    ye = jnp.asarray([4e-8, 1e-4])
    d = Drive(jnp.asarray(0.0), jnp.asarray(1e-6), jnp.asarray(20.0), jnp.asarray(1.0))
    dy = I.IDM(P, [eff]).rates(0.0, jnp.concatenate([core, ye]), d)
    dp = P.m1 * dy[1] + P.m2 * dy[3] + eff.m_t * dy[7]
    k = 1 / eff.C
    c = 2 * eff.zeta * jnp.sqrt(k * eff.m_t)
    np.testing.assert_allclose(float(dp), float((-k * ye[0] - c * ye[1]) * 1e-6), rtol=1e-9)
    assert float(eff.track_velocity(0.0, core, ye, P)) == 1e-4
    assert float(E.MountCompliance().track_velocity(0.0, core, ye, P)) == 0.0


def test_rate_dependent_hysteresis_scales_with_rate_and_saturates():
    e = E.RateDependentHysteresis(0.5)
    slow = e.hysteresis_increment(0.0, 0.0, None, 1.0, 1.0, 1.0, P)  # 1 V/s
    ref = e.hysteresis_increment(0.0, 0.0, None, 1.0, 1e5, 1.0, P)  # = V_ref
    fast = e.hysteresis_increment(0.0, 0.0, None, 0.0, 1.0, 1.0, P)  # dt = 0: vertical
    np.testing.assert_allclose([slow, ref, fast], [1.0, 1.25, 1.5], rtol=1e-4)


def test_sensor_gain_reads_gain_and_square():
    e = E.SensorGain(g=0.02, c2=0.01)
    x = 5e-6
    np.testing.assert_allclose(
        float(e.measure(0.0, x, None, None, P)), 1.02 * x + 0.01 * x**2 / 1e-5, rtol=1e-14
    )


@pytest.fixture(scope="module")
def ramp_hold():
    # 0 -> 100 V in 0.5 ms, then held: first-order responses have closed forms
    t = np.array([0.0, 5e-4, 2e-2])
    return W.sampled(t, np.array([0.0, 100.0, 100.0])), np.linspace(0, 2e-2, 401)


def test_amplifier_and_sensor_lag_follow_the_first_order_ramp_response(ramp_hold):
    w, ts = ramp_hold
    tau_a, tau_s = 5e-5, 8e-5
    p0 = I.IDMParams(alpha=0.0)
    tr = I.simulate_fixed_body(
        I.IDM(p0, [E.AmplifierBandwidth(tau_a), E.SensorLowpass(tau_s)]), w, 1, ts=ts
    )
    a = 100.0 / 5e-4
    m = ts <= 5e-4
    u_exact = a * (ts[m] - tau_a * (1 - np.exp(-ts[m] / tau_a)))
    np.testing.assert_allclose(np.asarray(tr.extra[m, 0]), u_exact, atol=1e-4)
    # both settle: x_p -> d33 V (no hysteresis, quasi-static) long after the ramp
    np.testing.assert_allclose(float(tr.x[-1]), float(p0.d33) * 100, rtol=1e-4)
    # the sensor reads less than the PE end while it moves
    i = np.searchsorted(ts, 5e-4)
    assert float(tr.x[i]) < float(tr.xp[i]) - 1e-7


@pytest.mark.parametrize("k2", [0.25, 0.5, 2.0])
def test_second_order_amplifier_follows_scipys_ramp_response(ramp_hold, k2):
    """k2 tau^2 V_pe'' + tau V_pe' + V_pe = V against scipy.signal.lsim of the same
    transfer function (the held ramp to 100 V); its report's -3 dB bandwidth is where
    scipy's frequency response falls to 1/sqrt(2)."""
    from scipy import signal

    w, ts = ramp_hold
    tau = 4e-5
    amp = E.AmplifierBandwidth(tau, k2)
    tr = I.simulate_fixed_body(I.IDM(I.IDMParams(alpha=0.0), [amp]), w, 1, ts=ts)
    sys_ = signal.lti([1.0], [k2 * tau * tau, tau, 1.0])
    tt = np.linspace(0, ts[-1], 20001)
    _, u, _ = signal.lsim(sys_, np.minimum(tt / 5e-4, 1.0) * 100.0, tt)
    np.testing.assert_allclose(np.asarray(tr.extra[:, 0]), np.interp(ts, tt, u), atol=2e-3)
    rep = amp.report()
    _, h = signal.freqresp(sys_, [2 * np.pi * rep["f_c"]])
    np.testing.assert_allclose(abs(h[0]), 1 / np.sqrt(2), rtol=1e-6)
    np.testing.assert_allclose(rep["zeta"], 1 / (2 * np.sqrt(k2)), rtol=1e-12)


@pytest.mark.parametrize("k2", [0.0, 0.25, 1.0])
def test_sensor_reading_is_scipys_filter_of_the_pe_end(ramp_hold, k2):
    """The reading is the PE end's motion x_p through k2 tau^2 s'' + tau s' + s = x_p
    (scipy.signal.lsim of the simulated x_p, finely resampled)."""
    from scipy import signal

    w, ts = ramp_hold
    tau = 5e-5
    tt = np.linspace(0, ts[-1], 20001)
    tr = I.simulate_fixed_body(
        I.IDM(I.IDMParams(alpha=0.0), [E.SensorLowpass(tau, k2)]), w, 1, ts=tt
    )
    sys_ = signal.lti([1.0], [k2 * tau * tau, tau, 1.0] if k2 else [tau, 1.0])
    _, s, _ = signal.lsim(sys_, np.asarray(tr.xp), tt)
    np.testing.assert_allclose(np.asarray(tr.x), s, atol=2e-3 * float(np.max(tr.xp)))


def test_amplifier_below_the_second_order_floor_is_the_first_order_stage(ramp_hold):
    w, ts = ramp_hold
    run = lambda k2: I.simulate_fixed_body(  # noqa: E731
        I.IDM(I.IDMParams(alpha=0.0), [E.AmplifierBandwidth(5e-5, k2)]), w, 1, ts=ts
    )
    np.testing.assert_array_equal(np.asarray(run(0.0).x), np.asarray(run(0.01).x))


def test_piezo_creep_adds_a_slow_exponential_drift(ramp_hold):
    w, ts = ramp_hold
    p0 = I.IDMParams(alpha=0.0)
    k_c, tau_c = 0.05, 4e-3
    tr = I.simulate_fixed_body(I.IDM(p0, [E.PiezoCreep(k_c, tau_c)]), w, 1, ts=ts)
    late = ts > 3e-3
    x0 = float(p0.d33) * 100
    # after the ramp: x_p ~ x0 (1 + k_c (1 - exp(-(t - t_ramp/2)/tau_c))) to first order
    creep = (np.asarray(tr.x[late]) - x0) / x0
    expected = k_c * (1 - np.exp(-(ts[-1] - 2.5e-4) / tau_c))
    assert creep[-1] == pytest.approx(expected, rel=2e-3)
    # a monotone drift under constant voltage, once the PE's ringing (2 % damping) is gone
    assert np.all(np.diff(creep[ts[late] > 1.2e-2]) > 0)
