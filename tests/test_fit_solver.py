"""`fit(..., solver=...)`: another optimistix least-squares solver reaches the same optimum."""

import optimistix as optx
import pytest

import idm_jax as I
from idm_jax import synth
from idm_jax.fit import FitError, fit, fit_batch

FREE = ("alpha", "beta", "gamma")
TRUE = I.IDMParams(alpha=0.5, beta=0.01, gamma=0.002)
START = I.FixedBody(I.IDMParams(alpha=0.4, beta=0.012, gamma=0.001))


@pytest.fixture(scope="module")
def recs():
    return [
        synth.measure(
            I.FixedBody(TRUE),
            I.waveforms.ellipse(),
            2,
            fs=20e3,
            noise=5e-9,
            experiment="fixed_body",
            seed=s,
            name=f"r{s}.csv",
        )
        for s in range(2)
    ]


@pytest.mark.long  # the opt-in Dogleg solver (~35 s): IDM_LONG_TESTS=1
def test_dogleg_reaches_the_levenberg_marquardt_optimum_in_fewer_steps(recs):
    dogleg = optx.Dogleg(rtol=1e-8, atol=1e-4)
    for r in recs:
        lm = fit(START, [r], FREE)
        dl = fit(START, [r], FREE, solver=dogleg)
        assert lm.success and dl.success
        for n in FREE:  # the same optimum, far inside the statistical error
            assert abs(dl.values[n] - lm.values[n]) < 1e-3 * lm.stderr[n]
        assert dl.n_iter < lm.n_iter
    # and in a batch, every lane with it
    batch = fit_batch(START, [[r] for r in recs], FREE, solver=dogleg)
    for b, r in zip(batch, recs):
        one = fit(START, [r], FREE, solver=dogleg)
        assert b.n_iter == one.n_iter
        for n in FREE:
            assert b.values[n] == pytest.approx(one.values[n], rel=1e-9)


def test_a_solver_that_is_not_a_least_squares_solver_is_refused(recs):
    with pytest.raises(FitError, match="least-squares solver"):
        fit(START, recs[:1], FREE, solver=optx.BFGS(rtol=1e-8, atol=1e-8))
