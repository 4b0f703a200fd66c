"""The paper's adaptive projection law (eqs. 6-9) with the project's regressor scaling."""

import numpy as np
import pytest

import idm_jax as I
from idm_jax import adaptive as A, synth

TRUE = dict(alpha=0.3, beta=0.02, gamma=0.005)
P = I.IDMParams(**TRUE)


@pytest.fixture(scope="module")
def exact():
    # noise-free state h of the rig under 30 triangle cycles, sampled at 100 kHz
    tr = I.simulate_fixed_body(P, I.waveforms.triangle(), 30, dt_save=1e-5)
    return np.asarray(tr.t), np.asarray(tr.V), np.asarray(tr.h)


def test_law_converges_to_the_true_parameters_on_noise_free_data_within_1_percent(exact):
    res = A.adaptive_identify(exact, P, passes=3)  # 90 cycles
    for n, v in TRUE.items():
        assert res.values[n] == pytest.approx(v, rel=0.01), (n, res.values[n])
    # it settles within the record and stays there (Fig. 7)
    assert res.time_to_converge(TRUE, tol=0.01) < res.t[-1]
    assert not res.projected


def test_projection_keeps_the_estimate_inside_the_ball(exact):
    M = 0.1  # the scaled truth has norm ~0.27: the ball must clip it
    res = A.adaptive_identify(exact, P, M_theta=M)
    norms = np.linalg.norm(res.theta_scaled, axis=1)
    assert res.projected
    assert np.all(norms <= M * (1 + 1e-12))
    assert norms.max() == pytest.approx(M, rel=1e-9)


def test_literal_unscaled_regressor_barely_moves_theta(exact):
    # the paper's defect 2 (docs/model.md): with phi in metres |phi|^2 ~ 1e-14 and the law is frozen
    res = A.adaptive_identify(exact, P, theta_scale=(1.0, 1.0, 1.0), h_scale=1.0)
    t, V, h = exact
    raw = A.regressor_matrix(h, V, float(P.d33))
    assert np.max(np.sum(raw**2, axis=1)) < 1e-10  # vs beta0 = 1000 in the denominator
    assert abs(res.values["alpha"]) < 1e-6 * TRUE["alpha"]


def test_midpoint_regressor_removes_the_euler_bias(exact):
    mid = A.adaptive_identify(exact, P, passes=3)
    eul = A.adaptive_identify(exact, P, passes=3, regressor="euler")
    err = lambda r: max(abs(r.values[n] / v - 1) for n, v in TRUE.items())  # noqa: E731
    assert err(mid) < err(eul)


def test_savitzky_golay_matches_polynomial_derivatives_exactly():
    t = np.linspace(0, 1, 101)
    x = 3 * t**3 - t**2 + 0.5
    dt = t[1] - t[0]
    np.testing.assert_allclose(A.savgol(x, 7, 3, 0, dt), x, atol=1e-12)
    np.testing.assert_allclose(A.savgol(x, 7, 3, 1, dt), 9 * t**2 - 2 * t, atol=1e-9)
    np.testing.assert_allclose(A.savgol(x, 7, 3, 2, dt), 18 * t - 2, atol=1e-6)


def test_h_recovered_through_eq6_identifies_alpha_and_beta_from_a_fast_record():
    rec = synth.measure(
        I.FixedBody(P),
        I.waveforms.triangle(),
        8,
        fs=1e6,
        noise=0.0,
        quantum=0.0,
        da_bits=None,
        experiment="fixed_body",
    )
    t, V, h = A.recover_h(rec, P, window=3, polyorder=2)
    tr = I.simulate_fixed_body(P, I.waveforms.triangle(), 8, ts=rec.t)
    assert np.sqrt(np.mean((h - np.asarray(tr.h)) ** 2)) < 0.01 * np.max(np.abs(tr.h))
    res = A.adaptive_identify((t, V, h), P, passes=3)
    assert res.values["alpha"] == pytest.approx(TRUE["alpha"], rel=0.02)
    assert res.values["beta"] == pytest.approx(TRUE["beta"], rel=0.03)


def test_bad_adaptive_input_is_refused():
    rec = synth.measure(P, I.waveforms.triangle(), 1, fs=20e3, name="step.csv")
    with pytest.raises(A.AdaptiveError, match="fixed_body"):
        A.adaptive_identify(rec, P)
    with pytest.raises(A.AdaptiveError, match="constant"):
        A.adaptive_identify((np.arange(5.0), np.zeros(5), np.zeros(5)), P)
    with pytest.raises(A.AdaptiveError, match="regressor"):
        A.adaptive_identify((np.arange(5.0), np.arange(5.0), np.arange(5.0)), P, regressor="rk4")
    with pytest.raises(A.AdaptiveError, match="odd"):
        A.savgol(np.arange(10.0), 4, 2)


@pytest.fixture(scope="module")
def independent_fixed(tmp_path_factory):
    # fixed-body records that idm_jax did not make (tests/independent.py: scipy, 12-bit
    # held command, white + 1/f noise of 4.2 nm in all, c_p and d33 off the defaults)
    from independent import make

    folder = tmp_path_factory.mktemp("fixed")
    plan = [("fixed_triangle_60V.csv", "triangle", "forward", 60.0, 5, "fixed_body")]
    truth = make(folder, seed=101, plan=plan)
    return truth, I.io.read_case(folder).recordings[0]


def test_filtered_law_identifies_the_loop_from_noisy_x_p_without_derivatives(independent_fixed):
    truth, rec = independent_fixed
    dev = truth["device"]
    p = I.IDMParams(d33=dev["d33"])  # c_p left at its default: 20 % off the device's
    res = A.filtered_identify(rec, p, passes=20)  # 100 cycles
    for n in ("alpha", "beta", "gamma"):
        assert res.values[n] == pytest.approx(dev[n], rel=0.05), (n, res.values[n], dev[n])
    assert not res.projected
    # the Savitzky-Golay law on the same record misses the weakly excited gamma
    sg = A.adaptive_identify(rec, p, passes=20, use_drive=False)
    assert abs(sg.values["gamma"] / dev["gamma"] - 1) > 0.05


def test_filtered_law_rejects_a_stepping_record_and_a_bad_bandwidth(independent_fixed):
    _, rec = independent_fixed
    import dataclasses

    with pytest.raises(A.AdaptiveError, match="fixed_body"):
        A.filtered_identify(dataclasses.replace(rec, experiment="stepping"))
    with pytest.raises(A.AdaptiveError, match="bandwidth"):
        A.filtered_identify(rec, bandwidth=-1.0)
