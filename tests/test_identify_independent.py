"""`identify` on recordings this code did not make (tests/independent.py): scipy-integrated,
zero-order-hold 12-bit command, white + 1/f sensor noise, nuisance constants perturbed.

The full-size version (five recordings, 15 cycles at 100 kHz, eight devices) is
``python scripts/identify_table.py OUT``; CI runs one small case.
"""

import numpy as np
import pytest
from independent import PLAN_SMALL, make

import idm_jax as I
from idm_jax.io import read_case


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    folder = tmp_path_factory.mktemp("independent")
    truth = make(folder, seed=1, plan=PLAN_SMALL, fs=50e3)
    case = read_case(folder)
    return truth, I.identify(case.recordings, known=case.parameters)


def test_identification_reaches_the_noise_floor_on_every_recording(identified):
    truth, res = identified
    assert res.success
    assert res.drive == "held"  # the data say the command was held, not analytic
    for name, rmse in res.fit.rmse.items():
        assert rmse < 1.1 * truth["noise"], name
        assert 0.7 < rmse / res.noise[name] < 1.3  # the noise estimate is honest


def test_determined_parameters_lie_within_three_standard_errors_of_the_truth(identified):
    truth, res = identified
    assert {"alpha", "beta", "mu_k", "sigma0"} <= set(res.determined)
    for n in res.determined:
        z = (res.values[n] - truth["device"][n]) / res.stderr[n]
        assert abs(z) < 3.0, (n, res.values[n], truth["device"][n], res.stderr[n])


def test_no_start_values_were_needed(identified):
    _, res = identified
    assert res.starts > 60  # screened starts across the search box
    assert [s.name for s in res.stages] == ["hysteresis", "friction", "joint"]
    assert np.isfinite([s.time_s for s in res.stages]).all()
