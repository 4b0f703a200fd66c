"""``idm identify``: the JSON report contract, plots, and never overwriting inputs."""

import json

import numpy as np
import pytest

import idm_jax as I
from idm_jax import io, synth
from idm_jax.cli import main

TRUE = I.IDMParams(alpha=0.5, beta=0.01, gamma=0.002)


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    # the same problem shape as tests/test_fit.py (2 cycles, 20 kHz): one compile
    d = tmp_path_factory.mktemp("case")
    rec = synth.measure(
        I.FixedBody(TRUE),
        I.waveforms.ellipse(),
        2,
        fs=20e3,
        noise=5e-9,
        experiment="fixed_body",
        seed=11,
        name="fixed_100V.csv",
    )
    io.write_case(d, [rec], description="synthetic fixed-body case")
    return d


@pytest.fixture(scope="module")
def report(case, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    rc = main(
        [
            "identify",
            str(case),
            "--report",
            str(out / "fit.json"),
            "--plots",
            str(out / "plots"),
            "--quiet",
        ]
    )
    assert rc == 0
    return json.loads((out / "fit.json").read_text()), out


def test_report_has_the_contract_keys_and_recovers_the_parameters(report):
    rep, out = report
    assert set(rep) >= {"params", "rmse", "warnings", "noise", "success", "starts", "determined"}
    # every parameter a fixed body excites, no friction
    assert set(rep["params"]) == {"d33", "c_p", "alpha", "beta", "gamma"}
    assert rep["success"] is True and rep["starts"] > 1
    assert set(rep["determined"]) <= set(rep["params"]) and "alpha" in rep["determined"]
    assert 0.8 < rep["rmse"]["fixed_100V.csv"] / rep["noise"]["fixed_100V.csv"] < 1.2
    for n, d in rep["params"].items():
        assert set(d) >= {"value", "stderr"}
        true = float(getattr(TRUE, n))
        assert abs(d["value"] - true) < 4 * d["stderr"]
    assert list(rep["rmse"]) == ["fixed_100V.csv"]
    assert 3e-9 < rep["rmse"]["fixed_100V.csv"] < 8e-9
    assert any("friction" in w for w in rep["warnings"])
    assert (out / "plots" / "fixed_100V_fit.png").stat().st_size > 10_000


def test_identify_refuses_to_overwrite_an_input_or_an_existing_report(case, report, capsys):
    before = (case / "fixed_100V.csv").read_bytes()
    assert main(["identify", str(case), "--report", str(case / "fixed_100V.csv")]) == 2
    assert main(["identify", str(case), "--report", str(case / "case.json"), "--force"]) == 2
    assert "input file" in capsys.readouterr().err
    assert (case / "fixed_100V.csv").read_bytes() == before
    _, out = report
    assert main(["identify", str(case), "--report", str(out / "fit.json")]) == 2
    assert "exists" in capsys.readouterr().err


@pytest.mark.parametrize("method", ["adaptive", "adaptive-filtered"])
def test_adaptive_method_reports_the_same_keys(case, tmp_path, method):
    rc = main(
        [
            "identify",
            str(case),
            "--report",
            str(tmp_path / "a.json"),
            "--method",
            method,
            "--quiet",
        ]
    )
    assert rc == 0
    rep = json.loads((tmp_path / "a.json").read_text())
    assert rep["method"] == method and set(rep["params"]) == {"alpha", "beta", "gamma"}
    assert np.isfinite(rep["rmse"]["fixed_100V.csv"])


def test_bad_case_gives_a_one_line_error(tmp_path, capsys):
    (tmp_path / "case.json").write_text("{broken")
    assert main(["identify", str(tmp_path), "--report", str(tmp_path / "r.json")]) == 2
    err = capsys.readouterr().err
    assert "malformed JSON" in err and "Traceback" not in err


def test_a_fit_stopped_short_of_the_noise_fails_unless_allowed(case, tmp_path, capsys):
    rep_path = tmp_path / "short.json"
    args = [
        "identify",
        str(case),
        "--report",
        str(rep_path),
        "--max-steps",
        "1",
        "--starts",
        "4",
        "--quiet",
    ]
    assert main(args) == 1  # a runtime failure, not a usage error
    rep = json.loads(rep_path.read_text())  # the report is written all the same
    assert rep["success"] is False
    assert any("noise" in w for w in rep["warnings"])
    assert "did not converge" in capsys.readouterr().err
    assert main(args + ["--force", "--allow-unconverged"]) == 0


def test_plots_and_start_values_are_checked_before_any_fit(case, report, tmp_path, capsys):
    _, out = report
    # an existing plot: refused before fitting (no report written)
    r = tmp_path / "r.json"
    assert main(["identify", str(case), "--report", str(r), "--plots", str(out / "plots")]) == 2
    assert not r.exists() and "exists" in capsys.readouterr().err
    # a start value for a parameter that is not fitted is refused, not silently applied
    assert (
        main(
            [
                "identify",
                str(case),
                "--report",
                str(r),
                "--free",
                "alpha,beta",
                "--start",
                "gamma=0.001",
            ]
        )
        == 2
    )
    assert "not fitted" in capsys.readouterr().err and not r.exists()
