"""The spring–slider experiment on records idm_jax did not make (tests/independent_slider.py:
scipy LSODA of a contact written by its frequency and damping ratio, power-law aging,
white + 1/f noise, spikes, quantisation)."""

from __future__ import annotations

import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from independent_slider import contact, force_record, write_case

from idm_jax import io, slider
from idm_jax._slider_events import slips
from idm_jax.io import DataError

M = 0.03
N = M * 9.81
RUNS = [(200.0, 1e-3), (200.0, 3e-3), (500.0, 1e-3), (500.0, 3e-3)]  # (k, v_drive)
MU_S, MU_K = 0.4, 0.3


def _contact(B=0.0):
    return contact(
        M, F_kin=MU_K * N, F_st0=MU_S * N, v_str=2e-3, f_contact=200.0, zeta=0.5, B=B, L=1e-5
    )


@pytest.fixture(scope="module")
def control_case(tmp_path_factory):
    return write_case(tmp_path_factory.mktemp("control"), _contact(), RUNS, N, 2.0, validate=(3,))


@pytest.fixture(scope="module")
def aging_case(tmp_path_factory):
    return write_case(
        tmp_path_factory.mktemp("aging"),
        _contact(B=0.003 * N),
        RUNS,
        N,
        2.0,
        seed=10,
        validate=(3,),
    )


@pytest.fixture(scope="module")
def control_report(control_case, tmp_path_factory):
    """`idm diagnose` on the control case, through the CLI."""
    out = tmp_path_factory.mktemp("report") / "report.json"
    cmd = [
        sys.executable,
        "-m",
        "idm_jax",
        "diagnose",
        str(control_case),
        "--report",
        str(out),
        "--quiet",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(out.read_text())


def test_case_reads_and_refuses(control_case, tmp_path):
    case = io.read_case(control_case)
    assert {r.experiment for r in case.recordings} == {"spring_slider"}
    assert case.recordings[0].F.shape == case.recordings[0].t.shape
    assert case.recordings[3].role == "validate"
    meta = json.loads((control_case / "case.json").read_text())
    bad = dict(meta, parameters={})
    folder = tmp_path / "bad"
    folder.mkdir()
    for item in meta["recordings"]:
        (folder / item["file"]).write_text((control_case / item["file"]).read_text())
    (folder / "case.json").write_text(json.dumps(bad))
    with pytest.raises(DataError, match="m_slider"):
        io.read_case(folder)
    bad = json.loads(json.dumps(meta))
    del bad["recordings"][1]["parameters"]["k_spring"]
    (folder / "case.json").write_text(json.dumps(bad))
    with pytest.raises(DataError, match="k_spring"):
        io.read_case(folder)
    bad = json.loads(json.dumps(meta))
    bad["recordings"][0]["experiment"] = "stepping"
    (folder / "case.json").write_text(json.dumps(bad))
    with pytest.raises(DataError, match="not both"):
        io.read_case(folder)


def test_slips_of_an_undamped_coulomb_limit():
    """Driven slowly against a stiff contact whose Stribeck speed lies between the drive
    and the slip velocities, the slider behaves as under Coulomb friction: the force
    peaks at F_s and drops to 2 F_c - F_s (an undamped slip), once per stick time
    2 (F_s - F_c) / (k v_d)."""
    k, v_d = 300.0, 1e-4
    c = contact(M, F_kin=MU_K * N, F_st0=MU_S * N, v_str=1e-3, f_contact=400.0, zeta=0.3)
    t, _, F = force_record(c, k, v_d, 8.0)
    ev = slips(t, F)
    peaks = np.array([F[a] for a, _ in ev])
    lows = np.array([F[b] for _, b in ev])
    assert len(ev) >= 3
    assert np.allclose(peaks, MU_S * N, rtol=0.005)
    assert np.allclose(lows, (2 * MU_K - MU_S) * N, rtol=0.03)
    period = np.diff([t[a] for a, _ in ev])
    assert np.allclose(period, 2 * (MU_S - MU_K) * N / (k * v_d), rtol=0.05)
    # the library's law in the same limit, from the generator's first stick phase
    fr = slider.SliderFriction(mu_s=MU_S, mu_k=MU_K, v_s=1e-3, sigma0=c["kc"], sigma1=c["cc"])
    rig = slider.SliderRig(
        m=jnp.asarray(M), N=jnp.asarray(N), k=jnp.asarray(k), v_d=jnp.asarray(v_d)
    )
    F_lib = slider.simulate(fr, rig, t, F0=float(F[0]))
    ev_lib = slips(t, F_lib)
    assert len(ev_lib) == len(ev)
    assert np.allclose([F_lib[a] for a, _ in ev_lib], peaks, rtol=0.005)
    assert np.allclose([F_lib[b] for _, b in ev_lib], lows, rtol=0.01)


def test_spring_force_gradient_matches_finite_differences():
    fr = slider.SliderFriction(mu_s=0.4, mu_k=0.3, v_s=2e-3, sigma0=3e4, sigma1=20.0)
    rig = slider.SliderRig(
        m=jnp.asarray(M), N=jnp.asarray(N), k=jnp.asarray(200.0), v_d=jnp.asarray(1e-3)
    )
    ts = jnp.linspace(0.0, 0.6, 61)

    def force_after_slip(mu_s):  # at 0.4 s: in the stick phase after the first slip
        y0 = slider.at_rest(jnp.asarray(0.08), 0.1, rig, fr.replace(mu_s=mu_s))
        return slider.spring_force(fr.replace(mu_s=mu_s), rig, y0, ts)[0][40]

    g = jax.jacfwd(force_after_slip)(0.4)
    fd = [(force_after_slip(0.4 + h) - force_after_slip(0.4 - h)) / (2 * h) for h in (1e-3, 1e-4)]
    assert float(fd[0]) == pytest.approx(float(fd[1]), rel=5e-3)  # converged differences
    assert abs(float(g)) > 0.1  # the slip's drop depends on mu_s
    # forward sensitivities through the adaptive solve (its step control included),
    # at the solver's tolerance: within 3 %, what Levenberg-Marquardt needs
    assert float(g) == pytest.approx(float(fd[1]), rel=3e-2)


def test_control_case_names_nothing_and_finds_the_levels(control_report):
    rep = control_report
    assert rep["experiment"] == "spring_slider"
    assert rep["detected"] == []
    p, se = rep["baseline"]["params"], rep["baseline"]["stderr"]
    # independent generator: levels within 1 % (its Stribeck and contact are LuGre's)
    assert p["mu_s"] == pytest.approx(MU_S, rel=0.01)
    assert p["mu_k"] == pytest.approx(MU_K, rel=0.01)
    assert all(np.isfinite(se[k]) and se[k] > 0 for k in ("mu_s", "mu_k"))
    noise = np.sqrt(np.mean([rep["noise"][k] ** 2 for k in rep["baseline"]["rmse_per_recording"]]))
    assert rep["final"]["rmse"] < slider.NOISE_FACTOR * noise
    assert rep["unmodelled"] is False
    assert rep["final"]["validate_rmse"] < 3.0 * noise
    assert {row["phase"] for row in rep["located"]} <= {"stick", "slip"}


@pytest.fixture(scope="module")
def aging_report(aging_case):
    return slider.diagnose(io.read_case(aging_case))


def test_aging_case_names_aging(aging_report):
    rep = aging_report
    assert [d["effect"] for d in rep["detected"]] == ["friction_aging"]
    b = rep["detected"][0]["params"]["b"]
    assert b > 0
    # the held-out run (another spring and velocity) is predicted at least twice better
    assert rep["final"]["validate_rmse"] <= 0.5 * rep["baseline"]["validate_rmse"]
    assert "static friction grows" in rep["verdict"]


def test_the_idm_diagnosis_refuses_a_spring_slider_case_by_name():
    from pathlib import Path

    from idm_jax.diagnose import diagnose
    from idm_jax.fit import FitError

    case = io.read_case(Path(__file__).parents[1] / "data/real/paper_friction_stickslip_enslyon")
    with pytest.raises(FitError, match="spring-slider case: diagnose it with idm_jax.slider"):
        diagnose(case)
