"""Exact exponents compiled into the solve (idm_jax._fold): same answers, never a wrong one.

The folded forms (the ellipse's and the triangle's closed-form fall, LuGre's |x|^1)
must give what the general formulas give, the boundary must fold only concrete values
(a traced p or n keeps the general form, so its derivative exists), and a folded
program used with other values must fail loudly.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import idm_jax as I
from idm_jax import waveforms as W
from idm_jax._fold import folds_for, with_folds
from idm_jax._simulate import DEFAULT_SOLVER, _simulate_final_jit, resolve_adjoint, step_budget
from idm_jax.waveforms import _fall_with_rates

SIGMA = jnp.concatenate(
    [jnp.linspace(-0.1, 1.1, 1201), jnp.array([0.0, 1.0, 1e-12, 1.0 - 1e-12, 1.0 - 1e-9])]
)


@pytest.mark.parametrize("p", [1.0, 2.0])
def test_closed_form_fall_equals_the_general_formula(p):
    general = jax.vmap(lambda s: _fall_with_rates(s, jnp.asarray(p)))(SIGMA)
    closed = jax.vmap(lambda s: _fall_with_rates(s, p))(SIGMA)  # a Python float: folded
    for g, c in zip(general, closed):
        np.testing.assert_allclose(np.asarray(c), np.asarray(g), rtol=0, atol=5e-14)


def test_only_exact_concrete_values_are_folded():
    m = I.IDM(I.IDMParams(alpha=0.0))
    assert folds_for(m, W.ellipse()) == (("n", 1.0), ("p", 2.0))
    assert folds_for(m, W.triangle()) == (("n", 1.0), ("p", 1.0))
    assert folds_for(m, W.superellipse(p=1.5)) == (("n", 1.0),)
    assert folds_for(I.IDM(I.IDMParams(n=1.2)), W.ellipse()) == (("p", 2.0),)
    assert folds_for(m, W.ellipse(), exclude=("n",)) == (("p", 2.0),)  # a fitted n
    # every lane of a batch must agree
    both = I.stack([W.ellipse(), W.triangle()])
    assert folds_for(m, both) == (("n", 1.0),)
    # a traced exponent is never folded
    seen = []
    jax.jit(lambda p: seen.append(folds_for(m, W.superellipse(p=p))) or p)(2.0)
    assert seen == [(("n", 1.0),)]


def test_folded_solve_equals_the_general_one():
    # (the triangle's closed form is checked against the general one above)
    p = I.IDMParams(alpha=0.1, beta=0.06, gamma=-0.06)
    w = W.ellipse()
    cfg = I.TSIT5_SOLVER  # at 1e-8 the two programs' rounding stays below 1e-12 m
    folded = I.simulate_final(p, w, 2, config=cfg)
    # under jit the waveform's p and the params' n are traced: the general program
    general = jax.jit(lambda p_, w_: I.simulate_final(p_, w_, 2, config=cfg).x1)(p, w)
    assert abs(float(folded.x1[-1]) - float(general[-1])) < 1e-12  # m: to the solver's rounding
    assert abs(float(folded.x1[-1])) > 1e-7  # it did step


def test_derivative_in_p_is_kept_where_p_is_traced():
    # (a p folded by mistake would give exactly zero). AD against central differences
    # at a tight tolerance: they agree to a few per cent, the gap of the friction law's
    # |v1| kink crossed inside RK steps (as in tests/test_design.py)
    p = I.IDMParams(alpha=0.0, beta=0.0, gamma=0.0)
    tight = I.SolverConfig(rtol=1e-9, atol=1e-9)

    def x1(pw):
        return I.simulate_final(p, W.superellipse(p=pw), 1, config=tight).x1[-1]

    g = float(jax.grad(x1)(2.0))
    fd = (float(x1(2.02)) - float(x1(1.98))) / 0.04
    assert abs(fd) > 1e-8
    assert g == pytest.approx(fd, rel=0.08)


def test_a_folded_program_used_with_other_values_fails_loudly():
    m = I.IDM(I.IDMParams(alpha=0.0))
    w_ell, w_tri = W.ellipse(), W.triangle()
    cfg = resolve_adjoint(with_folds(DEFAULT_SOLVER, m, w_ell))
    assert cfg.fold == (("n", 1.0), ("p", 2.0))
    ok = _simulate_final_jit(m, w_ell, 1, None, cfg, step_budget(w_ell, 1, cfg))
    assert np.all(np.isfinite(np.asarray(ok.x1)))
    bad = _simulate_final_jit(m, w_tri, 1, None, cfg, step_budget(w_tri, 1, cfg))
    assert np.all(np.isnan(np.asarray(bad.x1)))  # -> SimulationError at every entry point
    bad_n = _simulate_final_jit(
        I.IDM(I.IDMParams(alpha=0.0, n=2.0)), w_ell, 1, None, cfg, step_budget(w_ell, 1, cfg)
    )
    assert np.all(np.isnan(np.asarray(bad_n.x1)))
