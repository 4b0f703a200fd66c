"""`fit(..., solver=...)`: another optimistix least-squares solver reaches the same optimum."""

import logging
import threading

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

import idm_jax as I
from idm_jax import synth
from idm_jax._ahead import Ahead, Pending
from idm_jax.fit import RESIDUAL_SCALE, FitError, fit, fit_batch, residual_function
from idm_jax.fit._problem import AbstractProblem
from idm_jax.fit._solve import DECREMENT_RESOLVED, solve_batch, stack
from idm_jax.fit._solvers import GaussNewtonArmijo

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


def test_the_reported_jacobian_is_the_residuals_derivative_at_the_optimum(recs):
    """The result's Jacobian (read from the solver's last linearisation) against central
    differences of the residual at the fitted values."""
    res = fit(START, recs[:1], FREE)
    fn, _, info = residual_function(START, recs[:1], FREE)
    y = np.asarray(info.to_y(res.values))
    r0 = np.asarray(fn(jnp.asarray(y), info.args)) * RESIDUAL_SCALE
    assert np.allclose(res.residuals[recs[0].name], r0, rtol=0, atol=1e-13)
    for i, n in enumerate(FREE):
        s = info.specs[i]
        h = 1e-6
        yp, ym = y.copy(), y.copy()
        yp[i] += h
        ym[i] -= h
        rp, rm = (np.asarray(fn(jnp.asarray(v), info.args)) for v in (yp, ym))
        dr_dy = (rp - rm) / (2 * h)
        fd = dr_dy * RESIDUAL_SCALE / s.dvalue_dy(res.values[n])  # per unit of the value
        col = res.jacobian[:, i]
        assert np.linalg.norm(col - fd) < 1e-4 * np.linalg.norm(fd), n


def test_compile_only_leaves_nothing_to_compile_for_the_fit(recs, caplog):
    """`fit_batch(compile_only=True)` compiles the solver's programs: the fit that
    follows (other start values) compiles no solver step, start or final program."""
    starts = [{"alpha": 0.45}, {"alpha": 0.35}]
    assert fit_batch(START, [recs[:1]] * 2, FREE, starts=starts, compile_only=True) == []
    with jax.log_compiles(), caplog.at_level(logging.WARNING):
        out = fit_batch(START, [recs[:1]] * 2, FREE, starts=[{"alpha": 0.5}, {"alpha": 0.3}])
    compiled = [r.getMessage() for r in caplog.records if "XLA compilation" in r.getMessage()]
    assert not [m for m in compiled if "_batch" in m], compiled
    assert all(r.success for r in out)


def test_ahead_runs_jobs_in_order_and_a_failure_is_kept_not_raised():
    ran = []
    pending = Pending()

    def boom():
        raise RuntimeError("no")

    ahead = Ahead(
        [
            ("a", lambda: ran.append(("a", pending.get()))),
            ("b", boom),
            ("c", lambda: ran.append("c")),
        ]
    )
    pending.set("held")
    pending.set("drive")  # set once: the first value stays
    ahead.wait("a", "b", "c", "never given")
    assert ran == [("a", "held"), "c"]
    assert isinstance(ahead.failed["b"], RuntimeError) and set(ahead.failed) == {"b"}


def test_closing_ahead_waits_for_the_running_job_and_skips_the_rest():
    started, release, ran = threading.Event(), threading.Event(), []

    def slow():
        started.set()
        release.wait()
        ran.append("slow")

    ahead = Ahead([("slow", slow), ("later", lambda: ran.append("later"))])
    started.wait()
    closer = threading.Thread(target=ahead.close)
    closer.start()
    closer.join(timeout=0.2)
    assert closer.is_alive()  # close waits for the job that is running
    release.set()
    closer.join()
    ahead.wait("slow", "later")  # a skipped job counts as done: nobody waits forever
    assert ran == ["slow"]


class _Valley(AbstractProblem):
    """Rosenbrock's curved valley with noise on every residual row."""

    e: jax.Array
    stretch: jax.Array

    def residuals(self, y):
        m = self.e.shape[0] // 2
        return jnp.concatenate([30.0 * (y[1] - y[0] ** 2) + self.e[:m], 1.0 - y[0] + self.e[m:]])

    @property
    def n_data(self):
        return self.e.shape[0]


def test_a_small_gain_along_a_curved_valley_is_not_taken_for_convergence():
    """Levenberg-Marquardt's damped steps gain less than one residual variance long
    before the optimum of a curved valley; the decrement gate keeps it going. Distances
    are Mahalanobis distances d^2 = dy^T J^T J dy / s^2 at the optimum."""
    e = np.random.default_rng(0).standard_normal(200)
    problems = stack([_Valley(e=jnp.asarray(e), stretch=jnp.ones(2))])
    lm = optx.LevenbergMarquardt(rtol=1e-10, atol=1e-10)
    y0 = jnp.asarray([[-1.2, 1.0]])

    def run(**kw):
        return solve_batch(y0, problems, lm, max_steps=500, **kw)

    opt = run()
    J, s2 = opt.J[0], float(np.sum(opt.r[0] ** 2) / 200)
    assert int(opt.code[0]) == 0

    def d2(out):
        dy = out.y[0] - opt.y[0]
        return float(dy @ J.T @ J @ dy / s2)

    plain = run(chi2_tol=1.0)
    gated = run(chi2_tol=1.0, decrement_tol=1.0)
    assert d2(plain) > 30.0  # the plain small-gain test stops far off
    assert d2(gated) < 0.1 * d2(plain)
    assert int(gated.n_steps[0]) > int(plain.n_steps[0])


def test_a_lane_whose_linearised_optimum_is_resolved_stops_there():
    """Gauss-Newton from 5 standard errors off the valley's optimum: its first step
    lands within the resolved distance (decrement < 0.1 residual variances), and the
    gate stops it there instead of taking one more step to see a small gain."""
    e = np.random.default_rng(1).standard_normal(200)
    problems = stack([_Valley(e=jnp.asarray(e), stretch=jnp.ones(2))])
    lm = optx.LevenbergMarquardt(rtol=1e-12, atol=1e-12)
    opt = solve_batch(jnp.asarray([[-1.2, 1.0]]), problems, lm, max_steps=500)
    J, s2 = opt.J[0], float(np.sum(opt.r[0] ** 2) / 200)
    # 5 standard errors along the best-determined direction (where the valley is locally
    # linear: 0.0015 in y)
    w, V = np.linalg.eigh(J.T @ J / s2)
    y0 = opt.y[0] + 5.0 * V[:, 1] / np.sqrt(w[1])
    gn = GaussNewtonArmijo(rtol=1e-12, atol=1e-12)
    out = solve_batch(
        jnp.asarray([y0]), problems, gn, max_steps=50, chi2_tol=0.01, decrement_tol=10.0
    )
    dy = out.y[0] - opt.y[0]
    assert float(dy @ J.T @ J @ dy / s2) < DECREMENT_RESOLVED
    assert int(out.code[0]) == 0
    # step 1 accepts the start (decrement ~25), step 2 the Gauss-Newton point
    assert int(out.n_steps[0]) == 2


class _Asymptote(AbstractProblem):
    """A model term A exp(-y) u that can only shrink, against data whose residual has a
    part b u along it of the other sign: the fit runs off towards y -> inf, each step
    gaining less, while the linearised gain (the decrement) stays near b^2 |u|^2."""

    e: jax.Array
    u: jax.Array
    stretch: jax.Array

    def residuals(self, y):
        return 5.0 * jnp.exp(-y[0]) * self.u + self.e + 0.5 * self.u

    @property
    def n_data(self):
        return self.e.shape[0]


def test_a_run_off_along_an_asymptote_stops_once_its_steps_gain_nothing():
    """Above the decrement gate, a lane that keeps gaining goes on (the curved valley
    above); one whose last steps together gain less than chi2_tol residual variances
    stops, converged, although its decrement is still large."""
    rng = np.random.default_rng(2)
    e = rng.standard_normal(400)
    u = np.sign(rng.standard_normal(400))
    e = e - u * (u @ e) / (u @ u)  # the noise orthogonal to u
    problems = stack([_Asymptote(e=jnp.asarray(e), u=jnp.asarray(u), stretch=jnp.ones(1))])
    lm = optx.LevenbergMarquardt(rtol=1e-12, atol=1e-12)
    out = solve_batch(
        jnp.asarray([[0.0]]), problems, lm, max_steps=300, chi2_tol=1.0, decrement_tol=10.0
    )
    r = np.asarray(out.r[0])
    var = float(r @ r) / 400
    decrement = float((u @ r) ** 2 / (u @ u)) / var
    assert decrement > 10.0  # the gate alone would keep it going
    assert int(out.code[0]) == 0
    assert int(out.n_steps[0]) < 60
    # where it stopped, what is left to gain along the run-off (to y = inf) is below one
    # residual variance
    a = 5.0 * float(np.exp(-out.y[0][0]))
    left = ((a + 0.5) ** 2 - 0.25) * float(u @ u) / var
    assert left < 1.0
