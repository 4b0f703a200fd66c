"""`identify` on recordings this code did not make (tests/independent.py): scipy-integrated,
zero-order-hold 12-bit command, white + 1/f sensor noise, nuisance constants perturbed.

The full-size versions (five recordings, 15 cycles at 100 kHz) are
``python scripts/identify_table.py OUT`` (eight devices) and
``python scripts/identify_compensate.py OUT`` (the identified compensator on the device);
CI runs one small case.
"""

import numpy as np
import pytest
from independent import PLAN_SMALL, make, play, step_per_cycle
from reference import DEFAULTS

import idm_jax as I
from idm_jax import waveforms as W
from idm_jax.compensator import compensate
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
    assert [s.name for s in res.stages] == ["hysteresis", "friction", "joint", "linearity"]
    # every parameter the data leave loose was probed on both sides
    lin = res.stages[-1]
    assert lin.starts == 2 * sum(np.isfinite(res.stderr[n]) for n in lin.free)
    assert set(lin.free) == set(res.fit.names) - set(res.determined) - _demoted(res)
    assert np.isfinite([s.time_s for s in res.stages]).all()


def _demoted(res):
    return {w.split(":")[0] for w in res.warnings if "(the data pin" in w}


def test_compensator_built_from_the_identified_parameters_removes_the_loss(identified):
    # the chain a lab runs: identify, compensate, drive the device itself (the independent
    # scipy model with its true constants) by the compensated command as the DA converter
    # plays it; loss = 100 (s0 - s) / s0 against the same device without hysteresis
    truth, res = identified
    P = {**DEFAULTS, **truth["device"]}
    desired = W.ellipse("forward")
    cycles, fs = 4, 50e3

    def loss(voltage, **over):
        t, _, x = play(voltage, cycles, fs, {**P, **over})
        return step_per_cycle(t, x)

    s0 = loss(desired.voltage, alpha=0.0)
    plain = 100 * (s0 - loss(desired.voltage)) / s0
    comp = compensate(res.params, desired, cycles, warn=False)
    compensated = 100 * (s0 - loss(comp.voltage)) / s0
    exact = compensate(
        I.IDMParams(**{n: P[n] for n in ("d33", "alpha", "beta", "gamma")}),
        desired,
        cycles,
        warn=False,
    )
    floor = 100 * (s0 - loss(exact.voltage)) / s0
    # measured: plain 61.7 %, identified 6.7 %, true parameters -0.9 %. This small case
    # (two fixed-body cycles at 50 kHz) pins d33 (1 - alpha) but leaves beta and gamma
    # 8-13 % off; the full-size chain is scripts/identify_compensate.py
    assert plain > 30.0  # alpha = 0.47: the hysteresis takes most of the step
    assert abs(floor) < 1.5  # the compensator itself, fed the truth
    assert abs(compensated) < 0.15 * plain, (plain, compensated, floor)
