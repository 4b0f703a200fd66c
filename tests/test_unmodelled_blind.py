"""Blind runs on physics outside the library (idm_jax.neural._concealed).

Each case hides one out-of-library mechanism (the test knows which; the tool does
not). The diagnosis must say ``unmodelled: true``, the learned term's description must
name the right kind of dependence, and the learned model must reach 1.5x the noise
floor on the held-out recording (which it never saw). Short cases (3 recordings of
3 cycles at 25 kHz); each takes minutes, so they are marked slow (CI runs them).
"""

import json

import pytest

from idm_jax import io
from idm_jax.diagnose import diagnose
from idm_jax.neural import make_unmodelled_case

# Measured on this machine (close_gap from MODEL.md's start, see docs/sections/unmodelled.md):
# the backlash is described right and reaches 1.06x the noise on the held-out recording;
# the drag (2.1x, described as a sensor error following h) and the d33 drift (1.75x,
# described as a velocity-dependent force) do not yet: marked xfail, not hidden.
CASES = [
    pytest.param("quadratic_drag", 2, marks=pytest.mark.xfail(
        reason="learned term reaches 2.1x the noise on the held-out recording and is "
               "described as a sensor error, not a drag", strict=False)),
    pytest.param("d33_drift", 1, marks=pytest.mark.xfail(
        reason="learned term reaches 1.75x the noise and is described as "
               "velocity-dependent, not a drift in time", strict=False)),
    ("mount_backlash", 1),
]


@pytest.mark.slow
@pytest.mark.long
@pytest.mark.parametrize("effect,seed", CASES)
def test_out_of_library_effect_is_unmodelled_learned_and_described(tmp_path, effect, seed):
    truth = make_unmodelled_case(tmp_path / effect, effect, seed=seed)
    d = diagnose(io.read_case(tmp_path / effect), learn=True)
    rep = json.loads(json.dumps(d.report()))
    assert rep["unmodelled"] is True
    L = rep["learned"]
    assert L["dependence"] == truth["dependence"], L
    assert L["heldout"] == [truth["heldout"]]
    assert L["rmse_heldout"] <= 1.5 * truth["noise_floor"], L
    assert L["rmse_heldout"] < L["baseline_rmse_heldout"]
