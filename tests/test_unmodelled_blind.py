"""Blind runs on physics outside the library (idm_jax.neural._concealed).

Each case hides one out-of-library mechanism (the test knows which; the tool does
not). The learned term's description must name the right kind of dependence and the
learned model must reach 1.5x the noise floor on the held-out recording (which it never
saw); through the diagnosis, the verdict must also be ``unmodelled: true``.

- ``test_learned_term_names_*`` (long): :func:`idm_jax.neural.close_gap`
  alone (the code path and decision rule the diagnosis calls when it finds
  ``unmodelled: true``) on the short case, from the default start, with the placement
  the score test ranks first, its refitted formula and the physics-library scan.
- ``test_learned_term_all_placements_*`` (long, ``IDM_LONG_TESTS=1``): close_gap's
  default (all four placements) at three drawn strengths per effect and two more drag
  strengths, ~2.5-4 min each.
- ``test_library_diagnosis_calls_*`` (long: the backlash and the drift): the library
  diagnosis (one round; the backlash goes on to the learned term) must end
  ``unmodelled: true`` with no effect named.
- ``test_out_of_library_effect_*`` (long): the whole diagnosis
  (``diagnose(case, learn=True)``: library first, then the learned term), many minutes.
"""

import json

import pytest

from idm_jax import IDM, IDMParams, io, neural
from idm_jax.diagnose import diagnose
from idm_jax.neural import make_unmodelled_case

# Measured on a 2-core machine (docs/learned-term.md, scripts/unmodelled_seeds.py):
# every case below reaches <= 1.06x the noise held out with close_gap's defaults; the
# quadratic drag through the refitted formula of the learned main-body force (0.98-1.04x
# at seeds 1-4; the MLP alone generalised to 1.9-4x), backlash and drift through the MLP
# or the formula, whichever generalises better.
# On backlash seed 1 (b = 4.3 nm) a noise estimate from first differences alone reads
# the weight's rattling in the play (~8 kHz) as noise, 5.77 nm against the true 4.04 nm,
# and the full diagnosis (library first) would stop at "nothing detected, unmodelled:
# false". The time-frequency estimate beside it (idm_jax.diagnose.noise_floor) gives
# 4.6 nm: the 6.27 nm residual is significant, unmodelled: true, and the learned term
# follows.
CASES = [("quadratic_drag", 2), ("d33_drift", 1), ("mount_backlash", 1)]


def _close_gap_blind(tmp_path, effect, seed, **kw):
    truth = make_unmodelled_case(tmp_path / effect, effect, seed=seed)
    L = neural.report_section(
        neural.close_gap(
            io.read_case(tmp_path / effect), IDM(IDMParams(alpha=0.3, beta=0.06, gamma=-0.06)), **kw
        )
    )
    assert L["dependence"] == truth["dependence"], L
    assert L["heldout"] == [truth["heldout"]]
    assert L["rmse_heldout"] <= 1.5 * truth["noise_floor"], L
    assert L["rmse_heldout"] < 0.85 * L["baseline_rmse_heldout"]
    L["_truth"] = truth
    return L


@pytest.mark.slow
@pytest.mark.parametrize(
    "effect,seed",
    [
        # 4-8 min each on 2 cores: IDM_LONG_TESTS=1 (CI checks the drag's refitted formula
        # in tests/test_symbolic.py and its verdict in tests/test_diagnose_blind.py). Drag
        # seed 1 is the drag seed whose score test ranks the main-body force in the first
        # two (seeds 2-4 rank it third: they need close_gap's default top=4, long tests)
        pytest.param("mount_backlash", 1, marks=pytest.mark.long),
        pytest.param("d33_drift", 1, marks=pytest.mark.long),
        pytest.param("quadratic_drag", 1, marks=pytest.mark.long),
    ],
)
def test_learned_term_names_the_dependence_and_reaches_the_noise(tmp_path, effect, seed):
    # CI size: the placement the score test ranks first is fitted (24 LM steps), its
    # formula refitted, the physics-library scan's best four refitted, and the held-out
    # error picks among them -- close_gap's code path and decision rule, at a third of
    # the cost of fitting all four MLPs
    L = _close_gap_blind(tmp_path, effect, seed, top=1)
    assert len(L["candidates"]) == 1
    assert any(k.startswith("library:") for k in L["symbolic"])
    if effect == "quadratic_drag":
        # the drag is carried by a refitted formula, with the right coefficient, and the
        # library scan ranks the main body's v|v| first
        assert L["model"] == "symbolic" and L["placement"] == "main_force", L
        truth = L["_truth"]
        assert -L["terms"]["v|v|"] == pytest.approx(truth["params"]["c_d"], rel=0.1)
        assert max(L["library_scores"], key=L["library_scores"].get) == "main_force:v|v|"
    elif effect == "mount_backlash":
        # a position-dependent force in the weight's mount, saturating at the play's
        # half-width b (read off the saturation c / k_p)
        assert L["placement"] == "weight_force" and L["dependence"] == "position", L
        assert L["play_half_width_m"] == pytest.approx(L["_truth"]["params"]["b"], rel=0.2), L
    else:  # the drift: a stroke t V (d33 drifting), or the same force pair written as a
        # force in the weight's mount (-k_p S: the two tie, BIC decides); either way the
        # description reads the drift rate kappa off it
        assert L["placement"] in ("stroke", "weight_force") and "t*V" in L["terms"], L
        truth = L["_truth"]
        assert L["d33_drift_per_s"] == pytest.approx(truth["params"]["kappa"], rel=0.1), L


@pytest.mark.slow
@pytest.mark.long
@pytest.mark.parametrize("effect,seed", [("quadratic_drag", 2), ("quadratic_drag", 4)])
def test_learned_term_all_placements_drag(tmp_path, effect, seed):
    # the drag seeds whose score test ranks the main-body force third (c_d = 1.3e4 and
    # 2.8e4): close_gap's default fits all four placements and refits their formulas
    L = _close_gap_blind(tmp_path, effect, seed)
    assert L["model"] == "symbolic" and L["placement"] == "main_force", L
    assert -L["terms"]["v|v|"] == pytest.approx(L["_truth"]["params"]["c_d"], rel=0.1)


@pytest.mark.slow
@pytest.mark.long
@pytest.mark.parametrize(
    "effect,seed",
    [
        ("mount_backlash", 1),
        ("mount_backlash", 2),
        ("mount_backlash", 4),
        ("d33_drift", 1),
        ("d33_drift", 3),
        ("d33_drift", 4),
    ],
)
def test_learned_term_all_placements_three_strengths(tmp_path, effect, seed):
    # close_gap's default (all four placements fitted), at three drawn strengths per
    # effect (backlash b = 4.3 / 3.6 / 5.8 nm, drift kappa = 16.8 / 12.1 / 21.6 /s;
    # ~2.5-4 min each here)
    L = _close_gap_blind(tmp_path, effect, seed)
    assert len(L["candidates"]) == 4


@pytest.mark.slow
@pytest.mark.long  # 10-20 min each on 2 cores: the learned term's claims run in CI above
@pytest.mark.parametrize("effect,seed", [("mount_backlash", 1), ("d33_drift", 1)])
def test_library_diagnosis_calls_the_residual_unmodelled(tmp_path, effect, seed):
    # the weak backlash (b = 4.3 nm, 1.55x the floor) is the hard one: the weight's
    # rattling in the play reads as noise to first differences (see noise_floor). It
    # goes on to the learned term (the MLP placement ranked first, its formula and the
    # library scan: the CI's backlash case of the whole path); the drift's learned term
    # is test_learned_term_names_* above.
    truth = make_unmodelled_case(tmp_path / effect, effect, seed=seed)
    learn = effect == "mount_backlash"
    d = diagnose(
        io.read_case(tmp_path / effect), learn=learn, max_effects=1, learn_options={"top": 1}
    )
    assert d.unmodelled is True
    assert [st.effect for st in d.detected] == []
    # the estimated floor is within 20 % of the truth (measured: +14 % backlash, +8 %
    # drift; first differences alone read the backlash's floor 43 % high)
    assert d.noise == pytest.approx(truth["noise_floor"], rel=0.2)
    if learn:
        L = json.loads(json.dumps(d.report()))["learned"]
        assert L["dependence"] == "position", L
        assert L["heldout"] == [truth["heldout"]]
        assert L["rmse_heldout"] <= 1.5 * truth["noise_floor"], L
        # the play's half-width, read off the mount force's saturation (c / k_p)
        assert L["play_half_width_m"] == pytest.approx(truth["params"]["b"], rel=0.2), L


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
