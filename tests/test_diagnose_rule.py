"""Pieces of the diagnosis's rule that need no fit."""

from types import SimpleNamespace

import numpy as np

from idm_jax.diagnose._progress import PRIOR_REFIT_SHARE, time_left
from idm_jax.diagnose._refit import _lowered
from idm_jax.diagnose._rule import _noise


def _rec(n):
    return SimpleNamespace(name="a.csv", fit_weights=lambda: np.ones(n))


def test_the_noise_floor_is_lowered_only_by_a_better_fit_with_a_residual():
    rng = np.random.default_rng(0)
    rec = _rec(4000)
    fine = SimpleNamespace(cost=1.0, residuals={"a.csv": 2e-9 * rng.standard_normal(4000)})
    sigma = 5e-9
    # a better fit whose residual is 2 nm white noise: the floor follows it (within 10 %)
    low = _lowered(sigma, fine, ssr0=2.0, recs=[rec])
    assert low == _noise(fine, [rec])
    assert abs(low - 2e-9) < 0.2e-9
    # a worse fit (a refit that diverged) leaves the floor alone, even with less noise
    assert _lowered(sigma, fine, ssr0=0.5, recs=[rec]) == sigma
    # a better fit with a flat residual (no noise left to read) never sets it to zero
    flat = SimpleNamespace(cost=1.0, residuals={"a.csv": np.full(4000, 3e-9)})
    assert _lowered(sigma, flat, ssr0=2.0, recs=[rec]) == sigma


def test_the_time_left_is_the_median_refit_times_the_refits_left():
    assert time_left(3, [10.0, 40.0, 12.0], 100.0).startswith("about 36 s left for 3 refit(s)")
    guess = time_left(2, [], 100.0)
    assert guess.startswith(f"about {2 * PRIOR_REFIT_SHARE * 100:.0f} s left")
    assert "guessed" in guess
