"""Feedforward hysteresis compensation (Section 7): the inverse Bouc-Wen drive."""

import warnings

import numpy as np
import pytest

import idm_jax as I
from idm_jax import compensator as C, waveforms as W

# A realistic hysteresis: the paper's ratios scaled by 1/100 (about 10 % stroke loss).
REAL = I.IDMParams(alpha=0.1, beta=6e-4, gamma=-6e-4)
LITERAL = I.IDMParams(alpha=10.0, beta=0.06, gamma=-0.06)  # the stroke decreases with V


def _stroke_error(params, desired, cycles=2):
    comp = C.compensate(params, desired, cycles, n_per_cycle=300)
    t, V, stroke = C.effective_stroke(params, comp, cycles, n_per_cycle=600)
    want = float(params.d33) * np.asarray(desired.voltage(t))
    amp = float(params.d33) * float(desired.V_max)
    return comp, t, np.max(np.abs(stroke - want)) / amp


@pytest.mark.parametrize("direction", ["forward", "backward"])
def test_compensated_stroke_follows_the_desired_one(direction):
    desired = W.ellipse(direction)
    comp, t, err = _stroke_error(REAL, desired)
    assert err < 0.005  # the brief's 0.5 % over a cycle; measured ~1e-7
    # without compensation the stroke is off by the hysteresis (~10 %)
    _, _, stroke0 = C.effective_stroke(REAL, desired, 2, n_per_cycle=600)
    want = float(REAL.d33) * np.asarray(desired.voltage(t))
    assert np.max(np.abs(stroke0 - want)) / (float(REAL.d33) * 100) > 0.05
    info = C.info(comp)
    assert info["clipped_fraction"] == 0 and info["non_invertible_fraction"] == 0
    assert info["V_raw_max"] > 100.0  # the compensator raises the voltage


def test_literal_parameters_invert_through_the_reversed_branch():
    # alpha = 10: d(d33 V - h)/dV ~ -9 d33 < 0, so V must move against V_d.
    comp, t, err = _stroke_error(LITERAL, W.ellipse())
    assert err < 0.005
    info = C.info(comp)
    assert info["V_raw_max"] <= 1e-9 and info["V_raw_min"] < -5.0


def test_compensator_clips_to_the_amplifier_with_a_warning():
    desired = W.ellipse(V_max=195.0)
    with pytest.warns(C.CompensatorClipWarning, match="clipped"):
        comp = C.compensate(REAL, desired, 2, n_per_cycle=300)
    V = np.asarray(comp.voltage(np.linspace(0, 3e-3, 3001)))
    assert V.max() <= 200.0 + 1e-12 and V.min() >= -200.0 - 1e-12
    assert C.info(comp)["clipped_fraction"] > 0


def test_no_hysteresis_means_no_compensation():
    p = I.IDMParams(alpha=0.0, beta=0.0, gamma=0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        comp = C.compensate(p, W.ellipse(), 2, n_per_cycle=300)
    t = np.linspace(0, 3e-3, 1001)
    assert np.allclose(np.asarray(comp.voltage(t)), np.asarray(W.ellipse().voltage(t)), atol=1e-9)


@pytest.mark.slow
def test_reproduction_entry_removes_the_displacement_loss(tmp_path):
    out = C.reproduction_entry(REAL, tmp_path, cycles=6)
    assert out["displacement_loss_percent"] > 5.0
    assert abs(out["compensated_displacement_loss_percent"]) < 0.05
    assert (tmp_path / "fig10_compensator.png").stat().st_size > 10_000
