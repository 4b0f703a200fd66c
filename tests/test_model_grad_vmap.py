"""Differentiability, batching, compilation and errors of :func:`idm_jax.simulate`.

Gradient accuracy, measured on this model (2 ellipse cycles, scaled Bouc-Wen values,
relative error of jax.grad against central differences of a Dopri8 rtol = atol = 1e-12
solve; the core builds reverse mode from forward-mode sensitivities, see SolverConfig):

| solver, rtol = atol | d x1/d sigma0 | d x1/d alpha | d x1/d t_r |
|---|---|---|---|
| the default (Dopri8 unrolled, 1e-6, PI) | 1.1e-3 | 1.1e-4 | 4.0e-2 |
| diffrax.Tsit5, 1e-8, I (`TSIT5_SOLVER`) | 1.8e-3 | 3.2e-5 | 5.0e-2 |
| diffrax.Tsit5, 1e-10 | 2.5e-4 | 8.2e-5 | 3.6e-3 |
| diffrax.Tsit5, 1e-11 | 2.2e-5 | 1.2e-5 | 7.3e-4 |

(`python benchmarks/choose_default.py` prints the first rows for every candidate
default: near these tolerances the errors do not fall monotonically with rtol, because
the adaptive mesh decides where the stick-slip kinks fall.) A 1e-3 relative error at
the default tolerances holds for alpha and about holds for sigma0 (a small, delicate
sensitivity); the rise-time sensitivity converges slowly (the friction law's |v| kinks,
which the sensitivity crosses at every stick-slip transition). The tests assert the
measured levels with a margin, and that every error shrinks as the tolerances tighten.
"""

from __future__ import annotations

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import idm_jax as I
from idm_jax import _simulate, waveforms as W

SCALED = dict(alpha=0.0625, beta=3.75e-4, gamma=-3.75e-4)
CYCLES = 2
X0 = np.array([1e6, 0.0625, 5e-4])  # sigma0 [N/m], alpha [-], t_r [s]
TIGHT = I.SolverConfig(rtol=1e-12, atol=1e-12, solver=diffrax.Dopri8(), max_steps_per_ms=20000)


def final_x1(x, config):
    p = I.IDMParams(**{**SCALED, "sigma0": x[0], "alpha": x[1]})
    return I.simulate(p, W.ellipse(t_r=x[2]), CYCLES, n_per_cycle=1, config=config).x1[-1]


@pytest.fixture(scope="module")
def fd_gradient():
    """Central differences (step 1e-4 relative) of a tightly toleranced solve."""
    steps = 1e-4 * X0
    g = []
    for i in range(3):
        dx = np.zeros(3)
        dx[i] = steps[i]
        up, down = (float(final_x1(jnp.asarray(X0 + s * dx), TIGHT)) for s in (1, -1))
        g.append((up - down) / (2 * steps[i]))
    return np.array(g)


def _relative_errors(config, fd):
    g = np.asarray(jax.grad(final_x1)(jnp.asarray(X0), config))
    assert np.all(np.isfinite(g))
    return np.abs(g - fd) / np.abs(fd)


@pytest.fixture(scope="module")
def default_errors(fd_gradient):
    return _relative_errors(I.SolverConfig(), fd_gradient)


def test_grad_of_final_x1_matches_finite_differences_at_default_tolerances(
    fd_gradient, default_errors
):
    # every sensitivity is really there (not a zero from a stop_gradient)
    assert np.all(np.abs(fd_gradient * X0) > 1e-10)  # > 0.1 nm per unit relative change
    err_sigma0, err_alpha, err_tr = default_errors
    assert err_sigma0 < 3e-3  # measured 1.1e-3: see the module docstring
    assert err_alpha < 1e-3  # measured 1.1e-4
    assert err_tr < 8e-2  # measured 4.0e-2


@pytest.mark.slow
def test_grad_error_shrinks_as_tolerances_tighten(fd_gradient, default_errors):
    tight_errors = _relative_errors(I.SolverConfig(rtol=1e-11, atol=1e-11), fd_gradient)
    assert np.all(tight_errors < default_errors)
    assert tight_errors[0] < 2e-4 and tight_errors[1] < 5e-5  # sigma0, alpha (measured 2e-5, 1e-5)
    assert tight_errors[2] < 3e-3  # t_r (measured 7e-4)
    assert tight_errors[2] < default_errors[2] / 5


@pytest.mark.slow
def test_forward_mode_jvp_equals_reverse_mode_grad():
    # jacfwd (diffrax ForwardMode) and jax.grad (assembled from jvps) agree exactly.
    f = lambda a: final_x1(jnp.array([1e6, a, 5e-4]), I.SolverConfig())  # noqa: E731
    g_rev = jax.grad(f)(0.0625)
    g_fwd = jax.jacfwd(f)(0.0625)
    np.testing.assert_allclose(g_rev, g_fwd, rtol=1e-10)


def test_vmap_over_a_batch_of_parameters_and_waveforms_equals_the_loop():
    alphas = jnp.array([0.0, 0.03, 0.0625, 0.1])
    sigma0s = jnp.array([5e5, 1e6, 2e6, 1e6])
    amplitudes = jnp.array([100.0, 60.0, 100.0, 80.0])
    rises = jnp.array([5e-4, 4e-4, 6e-4, 5e-4])

    def run(a, s, v, tr):
        return I.simulate(
            I.IDMParams(**{**SCALED, "alpha": a, "sigma0": s}),
            W.triangle(V_max=v, t_r=tr),
            2,
            n_per_cycle=20,
            config=I.TSIT5_SOLVER,
        ).x1

    batched = np.asarray(jax.vmap(run)(alphas, sigma0s, amplitudes, rises))
    looped = np.stack([np.asarray(run(*args)) for args in zip(alphas, sigma0s, amplitudes, rises)])
    assert batched.shape == (4, 41)
    assert np.ptp(batched[:, -1]) > 1e-8  # the batch members really differ
    # Equal to 0.01 nm at Tsit5's 1e-8: the batched solve rounds differently (vectorised
    # kernels), and the adaptive controller carries that to the solver's own error level
    # (~1e-14 m per step over ~3000 steps; at the default's looser 1e-6, ~0.03 nm); the
    # model's accuracy budget is 1 nm.
    np.testing.assert_allclose(batched, looped, rtol=0, atol=1e-11)


def test_repeated_calls_of_the_same_shape_compile_once():
    w = W.triangle()
    I.simulate(I.IDMParams(), w, 2, n_per_cycle=20)
    before = _simulate._simulate_jit._cache_size()
    for alpha, V_max, t_r in [(0.0, 100.0, 5e-4), (0.05, 80.0, 4e-4), (1.0, 120.0, 7e-4)]:
        I.simulate(
            I.IDMParams(alpha=alpha, sigma0=2e6),
            W.triangle(V_max=V_max, t_r=t_r),
            2,
            n_per_cycle=20,
        )
    assert _simulate._simulate_jit._cache_size() == before
    # a new shape (more save times) is a new compile: the counter does count
    I.simulate(I.IDMParams(), w, 2, n_per_cycle=21)
    assert _simulate._simulate_jit._cache_size() == before + 1


@pytest.mark.parametrize(
    "name, value",
    [("m1", -1.0), ("m2", 0.0), ("k_p", -2.77e7), ("mu_s", -0.1), ("sigma0", float("nan"))],
)
def test_bad_parameters_raise_parameter_error_naming_the_parameter(name, value):
    with pytest.raises(I.ParameterError, match=name):
        I.IDMParams(**{name: value})


def test_unknown_parameter_raises_parameter_error():
    with pytest.raises(I.ParameterError, match="unknown parameter"):
        I.IDMParams(mass=1.0)


def test_bad_waveforms_raise_waveform_error():
    with pytest.raises(I.WaveformError, match="t_r"):
        W.ellipse(t_r=3e-3)
    with pytest.raises(I.WaveformError, match="200"):
        W.triangle(V_max=250.0)


def test_too_small_step_budget_raises_simulation_error_with_the_fix():
    with pytest.raises(I.SimulationError, match="max_steps"):
        I.simulate(
            I.IDMParams(), W.triangle(), 2, n_per_cycle=20, config=I.SolverConfig(max_steps=50)
        )


def test_bad_call_arguments_raise_clear_errors():
    with pytest.raises(ValueError, match="cycles"):
        I.simulate(I.IDMParams(), W.ellipse(), 0)
    with pytest.raises(TypeError, match="waveform"):
        I.simulate(I.IDMParams(), "ellipse", 1)
