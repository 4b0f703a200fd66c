"""Blind diagnosis of concealed cases: the test knows what was concealed, the tool does not.

The cases are SHORT (three recordings of 2-3 cycles at 25 kHz: forward and backward
stepping, fixed body) but go through exactly the code path and decision rule of
``idm diagnose``: the tool reads only the case folder, never the truth. Noise 2-3 nm
and 10 nm quantisation, as the rig's sensor. The concealed-effect cases and the
out-of-library drag are marked slow; the effects beyond the external force
(DEFAULT_EFFECTS) are also `long` (IDM_LONG_TESTS=1); scripts/detection_table.py makes
the full-size table.
"""

import json

import numpy as np
import pytest

from idm_jax import io
from idm_jax.cli import main as idm_main
from idm_jax.diagnose import REPORT_KEYS, diagnose
from idm_jax.effects import VOCABULARY
from idm_jax.synth_cases import PAIRS, make_case

SEEDS = {"control": 101, "external_force": 202, "out_of_library": 303}


@pytest.fixture(scope="module")
def blind(tmp_path_factory):
    """Diagnose a case made with `effects`, handing the tool only the folder."""
    root = tmp_path_factory.mktemp("concealed")
    cache = {}

    def run(name, effects, seed):
        if name not in cache:
            truth = make_case(root / name, effects, size="short", seed=seed)
            case = io.read_case(root / name)
            assert "truth" not in json.dumps(json.loads((root / name / "case.json").read_text()))
            cache[name] = (truth, diagnose(case), root / name)
        return cache[name]

    return run


def _final_within_noise(d, truth):
    return d.final.rmse_total <= 1.5 * truth["noise_floor"]


def test_control_case_detects_nothing(blind):
    truth, d, _ = blind("control", [], SEEDS["control"])
    rep = d.report()
    assert tuple(rep) == REPORT_KEYS
    assert rep["detected"] == []
    assert rep["unmodelled"] is False
    assert _final_within_noise(d, truth)
    # the noise floor the tool estimates from the residual is the true one, +-15 %
    assert d.noise == pytest.approx(truth["noise_floor"], rel=0.15)


def test_concealed_external_force_is_named_first_and_fitted(blind):
    truth, d, _ = blind("external_force", ["external_force"], SEEDS["external_force"])
    rep = d.report()
    assert rep["detected"], "nothing detected"
    assert rep["detected"][0]["effect"] == "external_force"
    assert rep["unmodelled"] is False
    assert _final_within_noise(d, truth)
    assert rep["baseline"]["rmse"] > 3 * rep["final"]["rmse"]
    true_F = truth["effects"][0]["params"]["F_ext"]
    assert rep["detected"][0]["params"]["F_ext"] == pytest.approx(true_F, rel=0.1)
    assert rep["detected"][0]["delta_bic"] < -10


def test_cli_writes_exactly_the_report_keys_and_never_overwrites(blind, tmp_path, capsys):
    _, _, folder = blind("control", [], SEEDS["control"])
    out = tmp_path / "report.json"
    assert idm_main(["diagnose", str(folder), "--report", str(out), "--quiet"]) == 0
    rep = json.loads(out.read_text())
    assert tuple(rep) == REPORT_KEYS + ("idm_jax_version", "command")  # + how it was made
    assert rep["command"] == f"idm diagnose {folder} --report {out} --quiet"
    assert set(rep["baseline"]) == {"rmse", "params"}
    assert set(rep["final"]) == {"rmse"}
    for e in rep["located"]:
        assert set(e) == {"recording", "phase", "t_start", "t_end", "share"}
    assert "no missing physics" in capsys.readouterr().out
    # a second run refuses to overwrite the report, and never writes over an input
    assert idm_main(["diagnose", str(folder), "--report", str(out), "--quiet"]) == 2
    csv = folder / "fwd_ellipse_100V.csv"
    before = csv.read_bytes()
    assert idm_main(["diagnose", str(folder), "--report", str(csv), "--quiet", "--force"]) == 2
    assert csv.read_bytes() == before


def test_located_shares_sum_to_one_per_view(blind):
    _, d, _ = blind("external_force", ["external_force"], SEEDS["external_force"])
    from idm_jax.diagnose import locate

    loc = locate(d.case.recordings, d.baseline.residuals, d.baseline.predictions, min_share=0.0)
    # docs/data-formats.md: each entry's `share` is the share of the case's residual energy in that
    # (recording, phase). Two views label the samples: the drive phase (every sample of
    # every recording) sums to one over the case; the motion view (stick/slip) exists
    # only in stepping runs, so it sums to the stepping recordings' share, not to one.
    drive = sum(e["share"] for e in loc.located if e["phase"] not in ("stick", "slip"))
    assert drive == pytest.approx(1.0, abs=1e-9)
    assert sum(loc.by_recording.values()) == pytest.approx(1.0, abs=1e-9)
    stepping = {r.name for r in d.case.recordings if r.experiment == "stepping"}
    motion = [e for e in loc.located if e["phase"] in ("stick", "slip")]
    assert motion and {e["recording"] for e in motion} <= stepping
    step = sum(v for k, v in loc.by_recording.items() if k in stepping)
    assert sum(e["share"] for e in motion) == pytest.approx(step, abs=1e-9)
    # a constant force on the main body: the residual lives in the stepping runs
    assert step > 0.7


@pytest.mark.slow
# A drag quadratic in velocity, -c_d v|v|, is outside the library, but on a short case the
# paper's own friction law (sigma1, sigma2 and the Stribeck velocity v_s fitted with the
# rest) takes it up to the noise: what the paper's parameters can remove is not blamed on
# an effect. (Physics outside the library's and the paper's reach, the backlash and the
# drift, is called unmodelled: tests/test_unmodelled_blind.py, long.)
def test_a_residual_the_paper_can_absorb_is_not_blamed(blind):
    truth, d, _ = blind("out_of_library", ["quadratic_drag"], SEEDS["out_of_library"])
    rep = d.report()
    assert rep["detected"] == []
    assert rep["unmodelled"] is False
    assert d.baseline.rmse_total <= 1.15 * truth["noise_floor"]
    # it is the friction law's parameters that take it up (held at their assumed values,
    # the same case stops at 1.46x the noise: docs/diagnosis.md)
    assert "v_s" in d.baseline.names and "sigma2" in d.baseline.names


#: the concealed-effect cases run by default: none beyond the external force of the fast
#: tests above (each takes 1.5-4 min on a 2-core machine; the suite must stay well under
#: CI's 30 min), the rest are `long` (IDM_LONG_TESTS=1)
DEFAULT_EFFECTS: tuple[str, ...] = ()
#: normal_force_modulation (seed 405, kappa = -0.0704) used to stop in a local minimum
#: (kappa -0.033, 6.7x the noise); the restart of a refit that stops above the noise
#: (diagnose/_core.py) finds kappa = -0.0706, 3.8 nm = the noise floor (measured
#: 2026-12-13, 245 s on the loaded 2-core machine).


def _effect_case(e):
    marks = [] if e in DEFAULT_EFFECTS else [pytest.mark.long]
    return pytest.param(e, marks=marks, id=e)


@pytest.mark.slow
@pytest.mark.parametrize("effect", [_effect_case(e) for e in VOCABULARY if e != "external_force"])
def test_every_concealed_effect_is_named_first(blind, effect):
    seed = 400 + VOCABULARY.index(effect)
    truth, d, _ = blind(effect, [effect], seed)
    rep = d.report()
    assert rep["detected"] and rep["detected"][0]["effect"] == effect, rep["detected"]
    assert _final_within_noise(d, truth)
    assert np.isfinite(rep["final"]["rmse"])


@pytest.mark.slow
@pytest.mark.long
@pytest.mark.parametrize("pair", list(PAIRS))
def test_two_concealed_effects_are_both_named(blind, pair):
    """Two effects at once: both named (the greedy second round, then the backward
    elimination keeps only what is needed), nothing else, and the fit reaches the noise."""
    seed = 500 + list(PAIRS).index(pair)
    truth, d, _ = blind(pair, PAIRS[pair], seed)
    rep = d.report()
    named = [e["effect"] for e in rep["detected"]]
    assert sorted(named) == sorted(PAIRS[pair]), named
    assert rep["unmodelled"] is False
    assert _final_within_noise(d, truth)
