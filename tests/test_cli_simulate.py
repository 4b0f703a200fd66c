"""The ``idm`` command line: simulate, simulate-fixed, reproduce (in-process via main())."""

from __future__ import annotations

import json

import numpy as np
import pytest

import idm_jax as I
import idm_jax.reproduce as R
from idm_jax import waveforms as W
from idm_jax.cli import main


def _read_csv(path):
    with open(path) as fh:
        header = fh.readline().strip().split(",")
    return header, np.loadtxt(path, delimiter=",", skiprows=1)


def test_simulate_writes_the_trajectory_and_prints_the_step(tmp_path, capsys):
    out = tmp_path / "traj.csv"
    rc = main(
        [
            "simulate",
            "--waveform",
            "triangle",
            "--cycles",
            "2",
            "--dt-save",
            "3e-5",
            "--set",
            "alpha=0.05",
            "--set",
            "sigma0=2e6",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    header, data = _read_csv(out)
    assert header == ["t", "V", "x1", "v1", "x2", "v2", "h", "z"]
    assert data.shape == (201, 8)
    # the same numbers as the Python API with the same settings
    tr = I.simulate(I.IDMParams(alpha=0.05, sigma0=2e6), W.triangle(), 2, ts=data[:, 0])
    np.testing.assert_allclose(data[:, 2], tr.x1, rtol=0, atol=1e-15)
    np.testing.assert_allclose(data[:, 1], tr.V, rtol=0, atol=1e-12)
    printed = capsys.readouterr().out
    net = data[-1, 2] - data[0, 2]
    assert f"{net * 1e6:.6f} um" in printed and f"{net / 2 * 1e6:.6f} um" in printed


def test_simulate_refuses_to_overwrite_without_force(tmp_path, capsys):
    out = tmp_path / "traj.csv"
    out.write_text("precious\n")
    rc = main(["simulate", "--cycles", "2", "--dt-save", "3e-5", "--out", str(out)])
    assert rc == 2
    assert out.read_text() == "precious\n"
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "refusing to overwrite" in err[0] and "--force" in err[0]


@pytest.mark.parametrize(
    "args, match",
    [
        (["--set", "mass=1"], "unknown parameter"),
        (["--set", "alpha"], "NAME=VALUE"),
        (["--set", "m1=-1"], "m1"),
        (["--rise", "4e-3"], "t_r"),
        (["--amplitude", "300"], "amplifier"),
        (["--cycles", "0"], "cycles"),
        (["--dt-save", "-1"], "dt-save"),
        (["--p", "3"], "superellipse"),
    ],
)
def test_bad_arguments_exit_2_with_one_line_reason(tmp_path, capsys, args, match):
    out = tmp_path / "x.csv"
    rc = main(["simulate", *args, "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("idm simulate: error:") and match in err[0]
    assert not out.exists()


def test_simulate_fixed_writes_the_rig_trajectory(tmp_path):
    out = tmp_path / "fixed.csv"
    rc = main(
        [
            "simulate-fixed",
            "--cycles",
            "2",
            "--dt-save",
            "3e-5",
            "--set",
            "alpha=0",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    header, data = _read_csv(out)
    assert header == ["t", "V", "xp", "vp", "h"]
    # no hysteresis: h stays 0 and the PE follows its free stroke d33 V = 12.4 um at
    # 100 V, overshooting a little (the ramp excites the lightly damped 6 kHz mode)
    np.testing.assert_allclose(data[:, 4], 0.0, atol=0)
    assert 1.24e-5 < np.max(data[:, 2]) < 1.2 * 1.24e-5


@pytest.mark.parametrize("cmd", ["simulate", "simulate-fixed", "reproduce"])
def test_every_command_has_help(cmd, capsys):
    with pytest.raises(SystemExit) as exc:
        main([cmd, "--help"])
    assert exc.value.code == 0
    assert "--out" in capsys.readouterr().out


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory):
    """`idm reproduce` on 4 cycles, with a stand-in compensator entry."""
    out = tmp_path_factory.mktemp("repro")
    calls = []

    def fake_entry(params, out_dir):
        calls.append(float(params.alpha))
        return {"compensated_displacement_loss_percent": 0.123}

    mp = pytest.MonkeyPatch()
    mp.setattr(R, "compensator_entry", fake_entry)
    try:
        rc = main(["reproduce", "--out", str(out), "--cycles", "4"])
    finally:
        mp.undo()
    return rc, out, calls


def test_reproduce_writes_figures_and_the_reproduction_table(reproduction, capsys):
    rc, out, calls = reproduction
    assert rc == 0
    for name in R.FIGURES:
        assert (out / name).stat().st_size > 5000, name  # a real PNG
    summary = json.loads((out / "reproduction.json").read_text())
    steps = summary["step_per_cycle_um"]
    assert set(steps) == {
        "ellipse_forward",
        "triangle_forward",
        "ellipse_backward",
        "triangle_backward",
    }
    # the paper's claims hold in the model with the chosen Bouc-Wen values
    assert steps["ellipse_forward"] > steps["triangle_forward"] > 0
    assert steps["ellipse_backward"] < steps["triangle_backward"] < 0
    assert summary["hysteresis_displacement_loss_percent"] == pytest.approx(9.4, abs=0.01)
    assert summary["literal"]["step_per_cycle_um"]["ellipse_forward"] < -5  # runs backwards
    assert summary["chosen"]["alpha"] == pytest.approx(summary["parameters"]["alpha"])
    assert 0 < summary["parameters"]["alpha"] < 10
    # the compensator got the chosen (9.4 %) parameters, and its numbers were merged
    assert calls == [pytest.approx(summary["chosen"]["alpha"])]
    assert summary["compensated_displacement_loss_percent"] == 0.123
    md = (out / "reproduction.md").read_text()
    assert md.count("**confirmed**") >= 3 and "**refuted**" in md


def test_reproduce_refuses_to_overwrite_without_force(reproduction, capsys):
    rc, out, _ = reproduction
    before = (out / "reproduction.json").read_text()
    assert main(["reproduce", "--out", str(out), "--cycles", "4"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "refusing to overwrite" in err[0]
    assert (out / "reproduction.json").read_text() == before


def test_reproduce_rejects_too_few_cycles(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path / "r"), "--cycles", "2"]) == 2
    assert "cycles" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
