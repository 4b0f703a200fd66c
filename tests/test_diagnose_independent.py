"""The diagnosis on cases idm_jax did not make (tests/independent_effects.py: the device
and its effects written again from their physics, integrated by scipy, the DA
converter's held 12-bit command, nuisance constants off their assumed values, white +
1/f noise and a drifting sensor zero). The whole exam is ``python
scripts/diagnosis_exam.py OUT``; CI runs a control and one effect, small (three
recordings of 2-3 cycles at 50 kHz)."""

import math

import independent_effects as X
import pytest
from reference import DEFAULTS

from idm_jax.diagnose import diagnose
from idm_jax.io import read_case


@pytest.fixture(scope="module")
def exam(tmp_path_factory):
    root = tmp_path_factory.mktemp("exam")
    cache = {}

    def run(effect, seed, visibility=10.0):
        key = (effect, seed)
        if key not in cache:
            folder = root / f"{effect or 'control'}_{seed}"
            truth = X.make(folder, effect, seed, visibility=visibility)
            cache[key] = (truth, diagnose(read_case(folder)))
        return cache[key]

    return run


@pytest.mark.slow
def test_a_clean_device_with_a_drifting_sensor_is_not_blamed(exam):
    truth, d = exam(None, 1000)
    rep = d.report()
    assert rep["detected"] == []
    assert rep["unmodelled"] is False
    # the paper's model, every parameter the data excite free, explains it to the noise
    assert d.baseline.rmse_total <= 1.1 * truth["noise"]
    # and the noise estimated from the residual is the true floor's, +-15 %
    assert d.noise == pytest.approx(truth["noise"], rel=0.15)
    # and no candidate is refitted: none removes, by its score test, energy that
    # matters against the noise's (the rule's practical threshold)
    assert d.steps == []


@pytest.mark.slow
def test_a_force_along_the_track_is_named_and_fitted_to_the_noise(exam):
    # a track inclined by theta: gravity pulls the main body back, F = -m1 g sin(theta)
    truth, d = exam("external_force", 11)
    rep = d.report()
    assert [e["effect"] for e in rep["detected"]] == ["external_force"]
    assert rep["unmodelled"] is False
    assert d.final.rmse_total <= 1.2 * truth["noise"]
    m1 = {**DEFAULTS, **truth["device"]}["m1"]
    force = -m1 * 9.81 * math.sin(truth["effects"]["external_force"]["theta"])
    # within 25 %: the default sensor_offset="drift" takes part of the mean step rate
    # (the force's slope) into each run's drift term (measured: 20 % low)
    assert rep["detected"][0]["params"]["F_ext"] == pytest.approx(force, rel=0.25)
