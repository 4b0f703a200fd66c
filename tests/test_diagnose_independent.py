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


@pytest.mark.slow
def test_the_friction_search_with_the_effect_in_leaves_a_wrong_basin(exam):
    # The refit of a named effect starts at the baseline's friction, which took up what
    # it could of the effect; `_friction_restart` searches the friction box again with
    # the effect in. Here the start is made far off on purpose (friction values of
    # another device, two Levenberg-Marquardt steps): the search must find the
    # device's fit, to the noise, with the force right.
    import time

    import idm_jax as I
    from idm_jax import effects as E
    from idm_jax.diagnose._refit import _friction_restart
    from idm_jax.diagnose._setting import Setting
    from idm_jax.fit import fit

    truth, d = exam("external_force", 11)
    recs = d.case.recordings
    n = sum(len(r) for r in recs)
    setting = Setting(recs, recs, n, False, 1e-7, 3e-5, 40, False, time.perf_counter(), {})
    off = d.baseline.model.params.replace(mu_s=0.6, mu_k=0.35, sigma0=3e6, sigma2=5.0, v_s=3e-3)
    model = I.IDM(off, (E.ExternalForce(-0.01),))
    free = list(d.baseline.names) + ["external_force.F_ext"]
    res = fit(model, recs, free, max_steps=2, throw=False, atol=3e-5, rtol=1e-7)
    assert res.rmse_total > 2.0 * truth["noise"]  # the start is far from the device's fit
    out = _friction_restart("external_force", res, setting)
    assert out.rmse_total <= 1.1 * truth["noise"]
    m1 = {**DEFAULTS, **truth["device"]}["m1"]
    force = -m1 * 9.81 * math.sin(truth["effects"]["external_force"]["theta"])
    eff = next(e for e in out.model.effects if e.name == "external_force")
    assert float(eff.F_ext) == pytest.approx(force, rel=0.25)
