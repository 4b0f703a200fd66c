"""Batch least squares (idm_jax.fit): recovery, standard errors, batching, warnings."""

import numpy as np
import pytest

import idm_jax as I
from idm_jax import synth
from idm_jax.fit import FitError, fit, fit_batch, residual_function

# A cheap fixed-body problem: 2 ellipse cycles at 20 kHz (121 samples), Bouc-Wen values
# whose hysteresis is a few percent of the stroke (the literal alpha = 10 is the paper's
# defect 3), 5 nm sensor noise and the sensor's 10 nm quantum.
TRUE = I.IDMParams(alpha=0.5, beta=0.01, gamma=0.002)
START = I.IDMParams(alpha=0.4, beta=0.012, gamma=0.001)
FREE = ("alpha", "beta", "gamma")
NOISE = 5e-9


def _rec(seed, params=TRUE, cycles=2, name=None):
    return synth.measure(
        I.FixedBody(params),
        I.waveforms.ellipse(),
        cycles,
        fs=20e3,
        noise=NOISE,
        experiment="fixed_body",
        seed=seed,
        name=name or f"fixed_{seed}.csv",
    )


@pytest.fixture(scope="module")
def single():
    return fit(I.FixedBody(START), [_rec(0)], FREE)


@pytest.fixture(scope="module")
def batch():
    return fit_batch(I.FixedBody(START), [[_rec(s)] for s in range(24)], FREE)


def test_fixed_body_fit_recovers_bouc_wen_within_its_standard_errors(single):
    assert single.success
    for name in FREE:
        true = float(getattr(TRUE, name))
        err = abs(single.values[name] - true)
        assert err < 4 * single.stderr[name], (name, err, single.stderr[name])
        assert err < 0.05 * abs(true), (name, single.values[name], true)
    # the residual is the sensor noise plus the 10 nm quantisation (q^2/12)
    expected = np.sqrt(NOISE**2 + (10e-9) ** 2 / 12)
    assert 0.8 * expected < single.rmse_total < 1.2 * expected
    assert single.jacobian.shape == (121, 3)
    assert isinstance(single.model, I.FixedBody)
    np.testing.assert_allclose(np.diag(single.corr), 1.0)


def test_standard_errors_match_the_spread_over_noise_draws(batch):
    est = np.array([[r.values[n] for n in FREE] for r in batch])
    se = np.array([[r.stderr[n] for n in FREE] for r in batch])
    assert all(r.success for r in batch)
    spread = est.std(axis=0, ddof=1)
    ratio = spread / se.mean(axis=0)
    assert np.all(ratio > 1 / 1.5) and np.all(ratio < 1.5), ratio


def test_vmapped_batch_equals_the_single_fit(single, batch):
    for n in FREE:
        np.testing.assert_allclose(batch[0].values[n], single.values[n], rtol=1e-6)
        np.testing.assert_allclose(batch[0].stderr[n], single.stderr[n], rtol=1e-4)


def test_residual_function_matches_the_fit_residual(single):
    fn, y0, info = residual_function(I.FixedBody(START), [_rec(0)], FREE)
    y = info.to_y(single.values)
    r = np.asarray(fn(y, info.args)) * 1e-6
    np.testing.assert_allclose(r, single.residuals["fixed_0.csv"], atol=1e-12)
    assert info.names == FREE
    assert float(info.to_model(y0).params.alpha) == pytest.approx(0.4)


def test_data_that_cannot_separate_alpha_and_d33_raise_a_warning_naming_them():
    # beta = gamma = 0: h = alpha d33 V, x_p = d33 (1 - alpha) V: only the product is seen
    p = I.IDMParams(alpha=0.3, beta=0.0, gamma=0.0)
    rec = _rec(1, params=p, cycles=1)
    res = fit(I.FixedBody(p.replace(alpha=0.25)), [rec], ("alpha", "d33"), max_steps=20)
    joined = " ".join(res.warnings)
    assert "cannot separate" in joined and "alpha" in joined and "d33" in joined
    assert abs(res.corr[0, 1]) > 0.99


def test_bad_fit_requests_raise_fit_error():
    rec = _rec(0, cycles=1)
    with pytest.raises(FitError, match="unknown"):
        fit(I.FixedBody(START), [rec], ("alpah",))
    with pytest.raises(FitError, match="no recordings"):
        fit(I.FixedBody(START), [], FREE)
    with pytest.raises(FitError, match="positive start"):
        fit(I.FixedBody(START.replace(sigma2=0.0)), [rec], ("sigma2",))
    with pytest.raises(FitError, match="no effect named"):
        fit(I.FixedBody(START), [rec], ("amplifier_bandwidth.f_c",))
    with pytest.raises(FitError, match="no free parameters"):
        fit(I.FixedBody(START), [rec], ())


@pytest.mark.slow
def test_stepping_fit_recovers_friction_and_hysteresis_jointly():
    true = I.IDMParams(alpha=0.5, beta=0.01, gamma=0.002, mu_s=0.5, mu_k=0.4, sigma1=200.0)
    w = I.waveforms.ellipse(V_max=100.0)
    recs = [
        synth.measure(true, w, 2, fs=20e3, noise=2e-9, seed=3, name="fwd.csv"),
        synth.measure(
            true, I.waveforms.ellipse("backward"), 2, fs=20e3, noise=2e-9, seed=4, name="bwd.csv"
        ),
    ]
    start = true.replace(mu_s=0.55, mu_k=0.45, sigma1=250.0, alpha=0.45)
    free = ("mu_s", "mu_k", "sigma1", "alpha")
    res = fit(start, recs, free, max_steps=40)
    for n in free:
        t = float(getattr(true, n))
        assert abs(res.values[n] - t) < max(4 * res.stderr[n], 1e-12), (n, res.values[n], t)
        assert abs(res.values[n] - t) < 0.05 * abs(t)


class _Gain(I.AbstractEffect):
    """A sensor gain error (a stand-in effect to check the 'EFFECTNAME.FIELD' names)."""

    name = "sensor_gain"
    param_info = {"gain": ("log", 1.0)}
    gain: float = 1.02

    def measure(self, t, x, y, ye, params):
        return self.gain * x


def test_effect_parameters_are_addressed_by_effect_name_and_field():
    model = I.IDM(START, effects=(_Gain(),))
    rec = synth.measure(TRUE, I.waveforms.ellipse(), 1, fs=20e3, name="s.csv")
    fn, y0, info = residual_function(model, [rec], ("alpha", "sensor_gain.gain"))
    assert info.names == ("alpha", "sensor_gain.gain")
    np.testing.assert_allclose(np.asarray(y0), [1.0, np.log(1.02)])  # linear / log
    m = info.to_model(np.asarray([2.0, np.log(1.1)]))
    assert isinstance(m, I.IDM)
    assert float(m.params.alpha) == pytest.approx(0.8)
    assert float(m.effects[0].gain) == pytest.approx(1.1)
    with pytest.raises(FitError, match="has no field"):
        residual_function(model, [rec], ("sensor_gain.offset",))
