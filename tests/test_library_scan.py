"""The physics-library start (idm_jax.neural._library): its score statistic is the
first-order drop of the residual energy, and on a problem that is linear in the
coefficient (a sensor drift) it is exact: the refit lands on the concealed coefficient
and removes exactly the predicted energy.

"Exactly" means to the ODE solver's tolerance: the data are simulated with the fits' own
solver (`TSIT5_SOLVER`), and the refit simulates the recordings in a batched solve, whose
adaptive steps differ from the data's unbatched one by rounding, so its trajectory
differs by ~1e-12 m (1e-4 of the 6 nm drift's coefficient projected)."""

import dataclasses

import numpy as np
import pytest

import idm_jax as I
from idm_jax import IDM, IDMParams, waveforms as W
from idm_jax.neural._library import library_scan, scan_key
from idm_jax.synth import measure

P = IDMParams(alpha=0.3)


def _drifted(rec, rate, t_mid):
    return dataclasses.replace(rec, x=rec.x + rate * (rec.t - rec.t[0] - t_mid))


def test_library_scan_finds_a_sensor_drift_and_its_rate_exactly():
    rate = 2e-6  # [m/s]: a sensor drift, 6 nm over the 3 ms cycle
    model = IDM(P)
    train = [
        measure(
            model,
            W.ellipse("forward", 100.0),
            1,
            fs=25e3,
            noise=0.0,
            quantum=0.0,
            name="a.csv",
            config=I.TSIT5_SOLVER,
        )
    ]
    held = [
        measure(
            model,
            W.ellipse("forward", 70.0),
            1,
            fs=25e3,
            noise=0.0,
            quantum=0.0,
            name="b.csv",
            config=I.TSIT5_SOLVER,
        )
    ]
    span = max(float(r.t[-1] - r.t[0]) for r in train + held)
    train = [_drifted(r, rate, span / 2) for r in train]
    held = [_drifted(r, rate, span / 2) for r in held]
    noise = 1e-9
    scores, fits = library_scan(
        model, train, held, free=(), noise=noise, placements=("measurement",), top=1
    )
    best = max(scores, key=scores.get)
    assert best == ("measurement", "t")
    (f,) = fits
    assert scan_key(f) == "library:measurement:t"
    assert f.term.coefficients()["t"] == pytest.approx(rate, rel=1e-3)
    # linear in the coefficient: the score is the whole energy the refit removes
    ssr0 = sum(float(np.sum((rate * (r.t - r.t[0] - span / 2)) ** 2)) for r in train)
    assert scores[best] * noise**2 == pytest.approx(ssr0, rel=1e-6)
    assert f.rmse_train < 1e-12 and f.rmse_heldout < 1e-12  # drift: 1.7e-9 m rms
    # and the runner-up columns explain less
    assert all(v < scores[best] for k, v in scores.items() if k != best)


def test_library_scan_refits_given_pairs_from_given_starts():
    # `pairs`: refit exactly these (placement, column[, start]) in this order
    rate = 2e-6
    model = IDM(P)
    train = [
        _drifted(
            measure(
                model,
                W.ellipse("forward", 100.0),
                1,
                fs=25e3,
                noise=0.0,
                quantum=0.0,
                name="a.csv",
                config=I.TSIT5_SOLVER,
            ),
            rate,
            1.5e-3,
        )
    ]
    held = [
        _drifted(
            measure(
                model,
                W.ellipse("forward", 70.0),
                1,
                fs=25e3,
                noise=0.0,
                quantum=0.0,
                name="b.csv",
                config=I.TSIT5_SOLVER,
            ),
            rate,
            1.5e-3,
        )
    ]
    with pytest.raises(ValueError, match="no column 'nope' at placement 'measurement'"):
        library_scan(
            model,
            train,
            held,
            free=(),
            noise=1e-9,
            placements=("measurement",),
            pairs=[("measurement", "nope")],
        )
    scores, fits = library_scan(
        model,
        train,
        held,
        free=(),
        noise=1e-9,
        placements=("measurement",),
        pairs=[("measurement", "t", -3 * rate), ("measurement", "x")],
    )
    assert [scan_key(f) for f in fits] == ["library:measurement:t", "library:measurement:x"]
    # linear in the coefficient: from a start of the wrong sign it still lands on the rate
    assert fits[0].term.coefficients()["t"] == pytest.approx(rate, rel=1e-3)
    # a term proportional to the position itself cannot explain a drift
    assert fits[1].rmse_train > 100 * fits[0].rmse_train
