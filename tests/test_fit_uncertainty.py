"""The fit layer's standard errors and held-out error against an independent
least-squares computation (numpy's lstsq on a linear model: noise drawn many times,
refits without each recording)."""

from types import SimpleNamespace

import numpy as np
import pytest

from idm_jax.fit._specs import Spec
from idm_jax.fit._stats import loo_ssr, robust_stderr, uncertainty

NAMES = ("a", "b", "c")
TRUE = np.array([1.0, -2.0, 0.5])


def _specs():
    return [Spec(n, -1, n, "linear", 1.0) for n in NAMES]


def _design(n=300):
    t = np.linspace(0.0, 1.0, n)
    # a and c nearly alike (correlation ~0.95), b apart, columns of unlike scale
    return np.stack([np.sin(7 * t), 1e3 * (np.cos(3 * t) + t), np.sin(7 * t) + 0.3 * t**2], 1)


def test_standard_errors_equal_the_spread_of_least_squares_estimates_over_noise_draws():
    J, sigma = _design(), 0.01
    est, ses = [], []
    for k in range(2000):
        y = J @ TRUE + sigma * np.random.default_rng(k).standard_normal(J.shape[0])
        x = np.linalg.lstsq(J, y, rcond=None)[0]
        est.append(x)
        if k < 20:
            r = J @ x - y
            se, corr, _, _ = uncertainty(J, r, dict(zip(NAMES, x)), _specs(), NAMES)
            ses.append([se[n] for n in NAMES])
    np.testing.assert_allclose(np.mean(ses, 0), np.std(est, 0, ddof=1), rtol=0.15)
    c = np.corrcoef(np.asarray(est).T)
    np.testing.assert_allclose(corr, c, atol=0.05)


def test_an_exactly_degenerate_combination_gets_an_infinite_error_and_is_named():
    J = _design()
    J[:, 2] = J[:, 0]  # a and c act alike: only a + c is seen
    r = 0.01 * np.random.default_rng(0).standard_normal(J.shape[0])
    se, _, _, warn = uncertainty(J, r, dict(zip(NAMES, TRUE)), _specs(), NAMES)
    assert se["a"] == se["c"] == np.inf
    # b is untouched by it: its error is the one of a fit of (a + c, b)
    K = J[:, :2]
    want = np.sqrt(r @ r / (len(r) - 3) * np.linalg.inv(K.T @ K)[1, 1])
    np.testing.assert_allclose(se["b"], want, rtol=1e-8)
    assert "cannot separate a, c" in " ".join(warn)


def test_the_period_block_sandwich_agrees_with_the_white_errors_on_white_noise():
    J, sigma = _design(3000), 0.01
    r = sigma * np.random.default_rng(1).standard_normal(J.shape[0])
    se, _, _, _ = uncertainty(J, r, dict(zip(NAMES, TRUE)), _specs(), NAMES)
    rob = robust_stderr(J, r, np.array_split(np.arange(J.shape[0]), 100))
    np.testing.assert_allclose(rob, [se[n] for n in NAMES], rtol=0.35)


class _Rec:
    def __init__(self, name, n):
        self.name, self.n = name, n

    def fit_weights(self):
        return np.ones(self.n)


def _split_fit(J, y, sizes):
    x = np.linalg.lstsq(J, y, rcond=None)[0]
    r = J @ x - y
    recs, res, i = [], {}, 0
    for k, m in enumerate(sizes):
        recs.append(_Rec(f"r{k}", m))
        res[f"r{k}"] = r[i : i + m]
        i += m
    return SimpleNamespace(jacobian=J, residuals=res), recs


def test_held_out_error_equals_refits_without_each_recording_in_a_linear_model():
    rng = np.random.default_rng(5)
    sizes = (120, 150, 100)
    J = rng.standard_normal((sum(sizes), 3)) * [1.0, 1e3, 1e-2]
    y = J @ TRUE + 0.01 * rng.standard_normal(J.shape[0])
    fitres, recs = _split_fit(J, y, sizes)
    want, i = 0.0, 0
    for m in sizes:
        out = np.r_[0:i, i + m : J.shape[0]]
        x = np.linalg.lstsq(J[out], y[out], rcond=None)[0]
        e = J[i : i + m] @ x - y[i : i + m]
        want += float(e @ e)
        i += m
    assert loo_ssr(fitres, recs) == pytest.approx(want, rel=1e-8)


def test_held_out_error_stays_finite_where_one_recording_alone_sees_a_direction():
    # c acts almost only in the last recording: without it, c is a 1e-3 effect
    rng = np.random.default_rng(6)
    sizes = (150, 150, 150)
    J = rng.standard_normal((450, 3))
    J[:300, 2] *= 1e-3
    y = J @ TRUE + 0.01 * rng.standard_normal(450)
    fitres, recs = _split_fit(J, y, sizes)
    ssr = sum(float(r @ r) for r in fitres.residuals.values())
    # the plain one-step formula moves c by the noise over 1e-3: far out of the data
    A = J.T @ J
    Ji, ri = J[300:], fitres.residuals["r2"]
    e = ri + Ji @ np.linalg.pinv(A - Ji.T @ Ji) @ (Ji.T @ ri)
    assert float(e @ e) > 100 * ssr
    assert loo_ssr(fitres, recs) < 3 * ssr
