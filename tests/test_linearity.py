"""The probes of idm_jax._linearity: the linear profile trace and the growth of the
standard errors along it, on least-squares problems with a known answer."""

import numpy as np

from idm_jax.fit._stats import PROBE_SIGMAS, SE_GROWTH, se_growth, trace_point


def _jac(f, y, h=1e-6):
    return np.stack([(f(y + h * e) - f(y - h * e)) / (2 * h) for e in np.eye(y.size)], axis=1)


def test_a_linear_model_has_the_same_standard_errors_along_the_trace():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((50, 3)) + np.array([0.0, 0.5, 1.0])
    y0 = np.array([1.0, -2.0, 0.5])
    sigma = 0.1
    C = sigma**2 * np.linalg.inv(A.T @ A)
    for i in range(3):
        step = PROBE_SIGMAS * np.sqrt(C[i, i])
        yp = trace_point(y0, C, i, step)
        assert np.isclose(yp[i] - y0[i], step, rtol=1e-12)
        # the trace is the profile (the others re-optimised, in closed form) and the sum
        # of squares of the noise-free data rises there by step^2 / C_ii variances
        rise = np.sum((A @ (yp - y0)) ** 2) / sigma**2
        assert np.isclose(rise, PROBE_SIGMAS**2, rtol=1e-10)
        others = [j for j in range(3) if j != i]
        best = np.linalg.lstsq(A[:, others], -A[:, i] * step, rcond=None)[0]
        assert np.allclose(yp[others] - y0[others], best, atol=1e-12)
    assert np.allclose(se_growth(A, A), 1.0)


def test_the_stribeck_curve_pins_the_static_level_only_given_the_stribeck_velocity():
    # g(v) = mu_k + (mu_s - mu_k) exp(-(v/v_s)^2) seen above v = v_s only: a smaller v_s
    # hides mu_s, so its standard error at the estimate does not hold two standard
    # errors of log v_s away; mu_k, seen on the plateau, keeps its own
    v = np.linspace(0.1, 3.0, 60)

    def g(y):
        mu_k, mu_s, log_vs = y
        return mu_k + (mu_s - mu_k) * np.exp(-((v / np.exp(log_vs)) ** 2))

    y0 = np.array([0.4, 0.6, np.log(0.1)])
    J0 = _jac(g, y0)
    C = 0.006**2 * np.linalg.inv(J0.T @ J0)
    se = np.sqrt(np.diag(C))
    assert se[2] > 0.1 and se[1] < 0.1 * y0[1]  # v_s loose, mu_s pinned at the estimate
    growth = np.maximum(
        *[se_growth(J0, _jac(g, trace_point(y0, C, 2, s * PROBE_SIGMAS * se[2]))) for s in (1, -1)]
    )
    assert growth[1] > SE_GROWTH
    assert abs(growth[0] - 1.0) < 0.1
