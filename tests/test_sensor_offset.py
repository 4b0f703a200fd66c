"""The sensor's unknown zero (Recording.sensor_offset): an offset and a linear drift per
recording, solved in closed form inside every fit. The recording is the independent
scipy rig (tests/independent.py), its reading shifted by an offset and a drift that the
model does not have."""

import dataclasses

import independent as I0
import numpy as np
import pytest
from reference import DEFAULTS

import idm_jax as I
from idm_jax.fit import fit
from idm_jax.fit._problem import offset_columns
from idm_jax.io import DataError, Recording

# a rig without hysteresis (alpha = 0) is linear in d33: nothing of the model's can take
# up an offset or a drift (Bouc-Wen's start-up transient can, over two cycles)
P = {**DEFAULTS, **I0.draw_device(np.random.default_rng(3)), "alpha": 0.0}
FS = 50e3
NOISE = 3e-9
OFFSET, DRIFT = 25e-9, 40e-9  # a zero 25 nm off, drifting 40 nm over the record


@pytest.fixture(scope="module")
def drifting():
    t, V = I0.command("ellipse", "forward", 100.0, 2, FS)
    x = I0.respond(t, V, "fixed_body", P)
    rng = np.random.default_rng(0)
    meas = x + OFFSET + DRIFT * (t - t[0]) / (t[-1] - t[0]) + NOISE * rng.standard_normal(t.size)
    drive = {"shape": "ellipse", "direction": "forward", "V_max": 100.0, "T": 3e-3}
    rec = Recording(t, V, meas, name="rig.csv", experiment="fixed_body", drive=drive)
    return rec


def _fit(rec):
    start = I.IDMParams(**{k: v for k, v in P.items() if k in ("c_p", "alpha")})
    return fit(start.replace(d33=P["d33"] * 1.05), [rec], ("d33",), drive="held", throw=False)


def test_without_the_offset_the_fit_stays_above_the_noise(drifting):
    res = _fit(drifting)
    assert res.rmse_total > 3 * NOISE


def test_the_drift_is_solved_for_and_the_fit_reaches_the_noise(drifting):
    rec = dataclasses.replace(drifting, sensor_offset="drift")
    res = _fit(rec)
    assert res.rmse_total < 1.1 * NOISE
    # the residual is orthogonal to the offset and the drift (they were projected out)
    N = offset_columns([rec])
    r = res.residuals["rig.csv"]
    assert np.max(np.abs(N.T @ r)) < 1e-6 * np.linalg.norm(N, axis=0).max() * NOISE
    # and what the fit reports of the device is the device's
    assert abs(res.values["d33"] - P["d33"]) < 3 * res.stderr["d33"]
    # the prediction holds the offset and drift it solved for
    pred = res.predictions["rig.csv"]
    assert np.abs(np.mean(pred - drifting.x)) < NOISE


def test_a_constant_offset_leaves_the_drift_in_the_residual(drifting):
    res = _fit(dataclasses.replace(drifting, sensor_offset="constant"))
    drift_rms = DRIFT / np.sqrt(12)  # a ramp's RMS about its mean
    assert res.rmse_total > np.sqrt(NOISE**2 + 0.5 * drift_rms**2)


def test_an_unknown_mode_is_refused():
    with pytest.raises(DataError, match="sensor_offset"):
        Recording(np.arange(3.0), np.zeros(3), np.zeros(3), sensor_offset="linear")


def test_the_start_scan_of_the_diagnosis_solves_for_the_zero_too(drifting):
    """`prediction_ssr` (the diagnosis's start scan) ranks a model by the residual that
    the fits see: with the zero's drift solved for, the true rig is at the noise."""
    from idm_jax.diagnose._name import prediction_ssr

    model = I.IDM(I.IDMParams(**{k: v for k, v in P.items() if k in ("c_p", "alpha", "d33")}))
    rec = dataclasses.replace(drifting, sensor_offset="drift", drive_source="held")
    n = len(rec)
    assert prediction_ssr(model, [drifting]) > n * (3 * NOISE) ** 2
    assert prediction_ssr(model, [rec]) < n * (1.2 * NOISE) ** 2
