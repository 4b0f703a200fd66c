"""The diagnosis on two cases of the independent exam whose effect is far from linear
in its shape (tests/independent_effects.py: written from their physics, integrated by
scipy, the held 12-bit command, nuisance constants off, white + 1/f noise, a drifting
sensor zero): a track on a 1 kHz mount, and a second-order (Butterworth) amplifier.
At the default shape of the library's effect the score test ranks the mount fourth;
the probe shapes (a resonance grid, first and second order) name both."""

import independent_effects as X
import pytest

from idm_jax.diagnose import diagnose
from idm_jax.io import read_case


def _run(tmp_path, effect, seed):
    truth = X.make(tmp_path / effect, effect, seed, visibility=10.0)
    return truth, diagnose(read_case(tmp_path / effect), sensor_offset="auto")


@pytest.mark.slow
def test_a_track_on_a_resonant_mount_is_named_with_its_resonance(tmp_path):
    truth, d = _run(tmp_path, "mount_compliance", 11)
    rep = d.report()
    assert [e["effect"] for e in rep["detected"]] == ["mount_compliance"]
    # the resonance is what the records pin (the mass and the compliance trade off)
    f_t = rep["detected"][0]["params"]["f_t"]
    assert f_t == pytest.approx(truth["effects"]["mount_compliance"]["f_t"], rel=0.05)
    # measured 1.15x: the residual left is the baseline's, not the mount's
    assert d.final.rmse_total <= 1.25 * truth["noise"]


@pytest.mark.slow
def test_a_second_order_amplifier_is_named_with_its_natural_frequency(tmp_path):
    truth, d = _run(tmp_path, "amplifier_bandwidth", 11)
    amp = truth["effects"]["amplifier_bandwidth"]
    assert amp["zeta"] is not None  # this seed draws the second-order amplifier
    rep = d.report()
    assert [e["effect"] for e in rep["detected"]] == ["amplifier_bandwidth"]
    p = rep["detected"][0]["params"]
    assert p["f_n"] == pytest.approx(amp["f_a"], rel=0.05)
    assert p["zeta"] == pytest.approx(amp["zeta"], rel=0.1)
    assert d.final.rmse_total <= 1.1 * truth["noise"]


@pytest.mark.slow
def test_a_two_pole_sensor_is_named_or_reported_as_indistinguishable(tmp_path):
    # a lag after the sensor and one before the PE are alike on these records (both
    # refits reach the noise; measured: BIC prefers the sensor by 1 unit): whichever is
    # named, the other must be reported as an alternative, and nothing else named
    truth, d = _run(tmp_path, "sensor_lowpass", 11)
    rep = d.report()
    (named,) = rep["detected"]
    told = {named["effect"]} | {a["effect"] for a in named["alternatives"]}
    assert "sensor_lowpass" in told
    if named["effect"] != "sensor_lowpass":
        assert named["effect"] == "amplifier_bandwidth"
    assert d.final.rmse_total <= 1.1 * truth["noise"]
