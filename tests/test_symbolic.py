"""The symbolic term (idm_jax.neural._symbolic): its formula acts in the vector field
exactly as the physics it names, and its refit recovers a concealed coefficient."""

import math

import numpy as np
import pytest

import idm_jax as I
from idm_jax import IDM, IDMParams, io, waveforms as W
from idm_jax.neural import (
    D33Drift,
    NeuralFit,
    library_columns,
    make_symbolic_term,
    make_term,
    refit_symbolic,
)
from idm_jax.neural._term import INPUTS
from idm_jax.synth import SENSOR_QUANTUM, measure
from idm_jax.synth_cases import QuadraticDrag

P = IDMParams(alpha=0.3)
WAVE = W.ellipse("forward", 100.0)


def _sym(placement, coefs, f_extra=None):
    k = len(INPUTS[placement])
    return make_symbolic_term(placement, coefs, [0.0] * k, [1e-3] * k, {}, f_extra)


def test_symbolic_drag_is_the_quadratic_drag_in_the_vector_field():
    c = 2e4
    a = I.simulate(
        IDM(P, [_sym("main_force", {"v|v|": -c})]), WAVE, 2, n_per_cycle=60, config=I.TSIT5_SOLVER
    )
    b = I.simulate(IDM(P, [QuadraticDrag(c_d=c)]), WAVE, 2, n_per_cycle=60, config=I.TSIT5_SOLVER)
    # equal up to rounding: the two add the same force in another order, and the adaptive
    # mesh follows the last bits (0.7 pm after 2 cycles)
    assert np.max(np.abs(np.asarray(a.x1 - b.x1))) < 1e-11
    ref = I.simulate(IDM(P), WAVE, 2, n_per_cycle=60, config=I.TSIT5_SOLVER)
    assert np.max(np.abs(np.asarray(a.x1 - ref.x1))) > 1e-9  # and it did act


def test_symbolic_stroke_t_times_v_is_a_drift_of_d33():
    kappa = 20.0  # [1/s]: t*V's coefficient kappa*d33 [m/V/s] is a stroke kappa t d33 V
    a = I.simulate(
        IDM(P, [_sym("stroke", {"t*V": kappa * P.d33})]),
        WAVE,
        2,
        n_per_cycle=60,
        config=I.TSIT5_SOLVER,
    )
    b = I.simulate(IDM(P, [D33Drift(kappa=kappa)]), WAVE, 2, n_per_cycle=60, config=I.TSIT5_SOLVER)
    np.testing.assert_allclose(np.asarray(a.x2), np.asarray(b.x2), rtol=0, atol=1e-11)
    ref = I.simulate(IDM(P), WAVE, 2, n_per_cycle=60, config=I.TSIT5_SOLVER)
    assert np.max(np.abs(np.asarray(a.x2 - ref.x2))) > 1e-9


def test_mount_saturation_is_the_backlash_in_the_vector_field():
    # a play of half-width b withholds k_p b tanh(delta / b) from the PE's spring, between
    # the weight and the main body: the weight-mount formula c tanh(delta / w) with
    # c = k_p b and w = b (the column sign(delta)@0.01 at a compression spread of 100 b)
    from idm_jax.neural import MountBacklash

    b = 5e-9
    k = len(INPUTS["weight_force"])
    spread = [1e-3] * k
    spread[INPUTS["weight_force"].index("delta")] = b / 0.01
    term = make_symbolic_term(
        "weight_force", {"sign(delta)@0.01": float(P.k_p) * b}, [0.0] * k, spread, {}
    )
    a = I.simulate(IDM(P, [term]), WAVE, 2, n_per_cycle=60, config=I.TSIT5_SOLVER)
    ref = I.simulate(IDM(P, [MountBacklash(b=b)]), WAVE, 2, n_per_cycle=60, config=I.TSIT5_SOLVER)
    # equal up to rounding (the adaptive mesh follows the last bits: 3.8 pm after 2 cycles
    # of a ~10 um stroke)
    assert np.max(np.abs(np.asarray(a.x1 - ref.x1))) < 1e-11
    plain = I.simulate(IDM(P), WAVE, 2, n_per_cycle=60, config=I.TSIT5_SOLVER)
    assert np.max(np.abs(np.asarray(ref.x1 - plain.x1))) > 1e-9  # and the play did act


def test_library_columns_agree_between_numpy_and_one_jax_instant():
    import jax.numpy as jnp

    rng = np.random.default_rng(0)
    U = rng.normal(size=(3, 5)) * np.array([[1e-3], [1e-6], [1e-3]])
    center, spread = U.mean(axis=1), U.std(axis=1)
    cols = library_columns(INPUTS["main_force"], U, center, spread, f_extra=700.0)
    for j in range(U.shape[1]):
        one = library_columns(
            INPUTS["main_force"],
            jnp.asarray(U[:, j]),
            jnp.asarray(center),
            jnp.asarray(spread),
            700.0,
            jnp,
        )
        for n, col in cols.items():
            assert float(one[n]) == pytest.approx(col[j], rel=1e-12, abs=1e-300), n
    assert {"v|v|", "sign(v)", "t*x1", "sin", "cos"} <= set(cols)


def test_unknown_column_is_refused_by_name():
    with pytest.raises(ValueError, match="unknown library column"):
        _sym("stroke", {"v|v|": 1.0})


@pytest.mark.slow
def test_refit_symbolic_recovers_a_concealed_drag_and_the_hysteresis(tmp_path):
    # truth: alpha 0.2 and a drag c_d = 1.5e4; the refit starts at alpha 0.3 and a formula
    # with a third of the drag (what an MLP that traded the drag against the loop gives)
    truth = IDM(IDMParams(alpha=0.2), [QuadraticDrag(c_d=1.5e4)])
    recs = [
        measure(
            truth, W.ellipse("forward", A), 2, fs=25e3, noise=1e-9, seed=k, name=f"fwd_{A:.0f}V.csv"
        )
        for k, A in enumerate((100.0, 70.0))
    ]
    io.write_case(tmp_path / "c", recs, parameters={})
    recs = io.read_case(tmp_path / "c").recordings
    term = make_term("main_force", [0.0] * 3, [1e-3] * 3)
    model = IDM(P, [term])
    fit = NeuralFit(
        placement="main_force",
        model=model,
        term=term,
        values={"alpha": 0.3},
        rmse_train=math.nan,
        rmse_heldout=math.nan,
        rmse={},
        residuals={},
        predictions={},
        n_data=0,
        df=0.0,
        bic=0.0,
        lm_steps=0,
        time_s=0.0,
    )
    tr = I.simulate(IDM(P), recs[0].waveform(), 2, ts=recs[0].t - recs[0].t[0])
    v = np.asarray(tr.v1)
    analysis = {
        "terms": {"v|v|": -5e3},
        "center": [0.0, 0.0, 0.0],
        "f_extra": None,
        "col_std": {"v|v|": float(np.std(v * np.abs(v)))},
    }
    floor = math.sqrt(1e-9**2 + SENSOR_QUANTUM**2 / 12)
    s = refit_symbolic(
        fit, analysis, recs[:1], recs[1:], prior={"alpha": 0.3}, noise=floor, prior_rel=10.0
    )
    assert s.kind == "symbolic" and s.placement == "main_force"
    c = s.term.coefficients()
    assert set(c) == {"v|v|"}  # only the formula's columns move
    assert c["v|v|"] == pytest.approx(-1.5e4, rel=0.05)
    assert s.values["alpha"] == pytest.approx(0.2, rel=0.02)
    assert s.rmse_heldout < 1.1 * floor  # the other amplitude, never fitted, at the noise


def test_described_drift_reads_back_the_rate_of_d33(tmp_path):
    # a refitted stroke formula `c t V` is read as d33(1 + kappa t) with kappa = c / d33
    from idm_jax.neural import describe

    kappa = 20.0
    term = _sym("stroke", {"t*V": kappa * P.d33})
    model = IDM(P, [term])
    rec = measure(model, WAVE, 2, fs=25e3, noise=0.0, seed=0, name="r.csv")
    io.write_case(tmp_path / "c", [rec], parameters={})
    rec = io.read_case(tmp_path / "c").recordings[0]
    fit = NeuralFit(
        placement="stroke",
        model=model,
        term=term,
        values={},
        rmse_train=0.0,
        rmse_heldout=0.0,
        rmse={},
        residuals={},
        predictions={},
        n_data=0,
        df=0.0,
        bic=0.0,
        lm_steps=0,
        time_s=0.0,
        kind="symbolic",
    )
    L = describe(fit, [rec])
    assert L["model"] == "symbolic" and L["dependence"] == "time_drift"
    assert L["d33_drift_per_s"] == pytest.approx(kappa, rel=1e-9)
    assert "2 % per ms" in L["verdict"]
