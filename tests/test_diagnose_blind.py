"""Blind diagnosis of concealed cases: the test knows what was concealed, the tool does not.

The cases are SHORT (three recordings of 2-3 cycles at 25 kHz: forward and backward
stepping, fixed body) but go through exactly the code path and decision rule of
``idm diagnose``: the tool reads only the case folder, never the truth. Noise 2-3 nm
and 10 nm quantisation, as the rig's sensor. The long cases (every effect of the
vocabulary, the out-of-library drag) are marked slow; scripts/detection_table.py
makes the full-size table.
"""

import json

import numpy as np
import pytest

from idm_jax import io
from idm_jax.cli import main as idm_main
from idm_jax.diagnose import REPORT_KEYS, diagnose
from idm_jax.effects import VOCABULARY
from idm_jax.synth_cases import make_case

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
    assert tuple(rep) == REPORT_KEYS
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

    loc = locate(d.case.recordings, d.baseline.residuals, d.baseline.predictions,
                 min_share=0.0)
    drive = sum(e["share"] for e in loc.located if e["phase"] not in ("stick", "slip"))
    assert drive == pytest.approx(1.0, abs=1e-9)
    # a constant force on the main body: the residual lives in the stepping runs
    step = sum(v for k, v in loc.by_recording.items() if "fixed" not in k)
    assert step > 0.7


@pytest.mark.slow
def test_out_of_library_drag_is_unmodelled_not_misnamed(blind):
    truth, d, _ = blind("out_of_library", ["quadratic_drag"], SEEDS["out_of_library"])
    rep = d.report()
    assert rep["unmodelled"] is True
    assert rep["detected"] == []


@pytest.mark.slow
@pytest.mark.parametrize("effect", [e for e in VOCABULARY if e != "external_force"])
def test_every_concealed_effect_is_named_first(blind, effect):
    seed = 400 + VOCABULARY.index(effect)
    truth, d, _ = blind(effect, [effect], seed)
    rep = d.report()
    assert rep["detected"] and rep["detected"][0]["effect"] == effect, rep["detected"]
    assert _final_within_noise(d, truth)
    assert np.isfinite(rep["final"]["rmse"])
