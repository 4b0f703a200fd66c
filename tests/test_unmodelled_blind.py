"""Blind runs on physics outside the library (idm_jax.neural._concealed).

Each case hides one out-of-library mechanism (the test knows which; the tool does
not). The learned term's description must name the right kind of dependence and the
learned model must reach 1.5x the noise floor on the held-out recording (which it never
saw); through the diagnosis, the verdict must also be ``unmodelled: true``.

- ``test_learned_term_names_*`` (slow, CI): :func:`idm_jax.neural.close_gap` alone (the
  code path and decision rule the diagnosis calls when it finds ``unmodelled: true``)
  on the short case, from MODEL.md's start, with the two placements the score test
  ranks first; 176-188 s for both cases on 2 cores under a load of 3-5.
- ``test_learned_term_all_placements_*`` (long, ``IDM_LONG_TESTS=1``): close_gap's
  default (all four placements) at three drawn strengths per effect, ~2.5-4 min each.
- ``test_out_of_library_effect_*`` (long): the whole diagnosis
  (``diagnose(case, learn=True)``: library first, then the learned term), many minutes.
"""

import json

import pytest

from idm_jax import IDM, IDMParams, io, neural
from idm_jax.diagnose import diagnose
from idm_jax.neural import make_unmodelled_case

# Measured on this machine (docs/sections/unmodelled.md, scripts/unmodelled_seeds.py):
# backlash (seeds 1, 2, 4: 1.13x, 1.09x, 1.09x the noise held out, position) and the d33
# drift (seeds 1, 3, 4: 1.08x, 1.15x, 1.12x, drift in time) pass with all four placements; the
# quadratic drag is described right (a main-body force ~ v|v|) but stays at ~2x the
# noise held out: xfail, not hidden.
DRAG_XFAIL = pytest.mark.xfail(
    reason="quadratic drag: the friction law absorbs the drag at the baseline; the "
           "learned main-body force ~ v|v| fits the training recordings to ~1.25x the "
           "noise but generalises to ~2x on the held-out one", strict=False)
CASES = [pytest.param("quadratic_drag", 2, marks=DRAG_XFAIL),
         ("d33_drift", 1), ("mount_backlash", 1)]


def _close_gap_blind(tmp_path, effect, seed, **kw):
    truth = make_unmodelled_case(tmp_path / effect, effect, seed=seed)
    L = neural.report_section(neural.close_gap(io.read_case(tmp_path / effect),
                                               IDM(IDMParams(alpha=0.3)), **kw))
    assert L["dependence"] == truth["dependence"], L
    assert L["heldout"] == [truth["heldout"]]
    assert L["rmse_heldout"] <= 1.5 * truth["noise_floor"], L
    assert L["rmse_heldout"] < 0.85 * L["baseline_rmse_heldout"]
    return L


@pytest.mark.slow
@pytest.mark.parametrize("effect,seed", [
    # CI runs one case (the suite must stay well under 20 min on 2 cores); the backlash
    # runs with IDM_LONG_TESTS=1 and, at three strengths, in the long test below
    pytest.param("mount_backlash", 1, marks=pytest.mark.long), ("d33_drift", 1)])
def test_learned_term_names_the_dependence_and_reaches_the_noise(tmp_path, effect, seed):
    # CI size: the two placements the score test ranks first are fitted (24 LM steps
    # each) and the held-out error picks between them -- close_gap's code path and
    # decision rule, at half the cost of fitting all four (70-120 s per case on 2 cores)
    L = _close_gap_blind(tmp_path, effect, seed, top=2)
    assert len(L["candidates"]) == 2


@pytest.mark.slow
@pytest.mark.long
@pytest.mark.parametrize("effect,seed", [("mount_backlash", 1), ("mount_backlash", 2),
                                         ("mount_backlash", 4), ("d33_drift", 1),
                                         ("d33_drift", 3), ("d33_drift", 4)])
def test_learned_term_all_placements_three_strengths(tmp_path, effect, seed):
    # close_gap's default (all four placements fitted), at three drawn strengths per
    # effect (backlash b = 4.3 / 3.6 / 5.8 nm, drift kappa = 16.8 / 12.1 / 21.6 /s;
    # ~2.5-4 min each here)
    L = _close_gap_blind(tmp_path, effect, seed)
    assert len(L["candidates"]) == 4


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
