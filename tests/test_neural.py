"""The learned term (idm_jax.neural): nested at zero, acts where it says, and the
description tools read the physics back from known terms."""

import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import idm_jax as I
from idm_jax import IDM, IDMParams, effects as E, io, waveforms as W
from idm_jax.neural import (
    PLACEMENTS,
    make_term,
    make_unmodelled_case,
    spectrum,
    split_heldout,
    stlsq,
)
from idm_jax.neural._describe import describe
from idm_jax.neural._rig import close_gap_rig
from idm_jax.neural._term import INPUTS

P = IDMParams(alpha=0.3, beta=0.06, gamma=-0.06)
WAVE = W.ellipse("forward", 100.0)


def _term(placement, seed=0):
    k = len(INPUTS[placement])
    return make_term(placement, [0.0] * k, [1.0] * k, seed=seed)


def _constant(term, value):
    """The term with zero weights and an output bias that gives `value`."""
    b = jnp.full_like(term.weights.layers[-1].bias, value / term.out_scale)
    return eqx.tree_at(lambda t: t.weights.layers[-1].bias, term, b)


@pytest.fixture(scope="module")
def base():
    return I.simulate(IDM(P), WAVE, 1, n_per_cycle=60, config=I.TSIT5_SOLVER)


@pytest.mark.parametrize("placement", PLACEMENTS)
def test_zero_initialised_term_is_the_papers_model_to_rounding(base, placement):
    tr = I.simulate(IDM(P, [_term(placement)]), WAVE, 1, n_per_cycle=60, config=I.TSIT5_SOLVER)
    # to rounding: the two compiled programs may contract a multiply-add differently,
    # which moves an accepted step (measured 7e-13 m); a term that acted would move
    # the trajectory by orders more
    assert np.max(np.abs(np.asarray(tr.x - base.x))) < 5e-12


def test_constant_main_force_term_is_an_external_force():
    F = 0.05
    a = I.simulate(
        IDM(P, [_constant(_term("main_force"), F)]), WAVE, 1, n_per_cycle=60, config=I.TSIT5_SOLVER
    )
    b = I.simulate(IDM(P, [E.ExternalForce(F)]), WAVE, 1, n_per_cycle=60, config=I.TSIT5_SOLVER)
    assert np.max(np.abs(np.asarray(a.x1 - b.x1))) < 1e-12
    assert abs(float(a.net_displacement)) > 0  # and the force did move the main body


class _Stroke(I.AbstractEffect):
    """A constant extra free stroke through the core's own `stroke` hook."""

    S: float = 5e-8

    def stroke(self, t, ye, V, params):
        return self.S


def test_constant_stroke_term_is_the_cores_extra_stroke():
    # the learned stroke pushes both ends apart by k_p S, as the core's stroke hook does
    a = I.simulate(
        IDM(P, [_constant(_term("stroke"), 5e-8)]), WAVE, 1, n_per_cycle=60, config=I.TSIT5_SOLVER
    )
    b = I.simulate(IDM(P, [_Stroke()]), WAVE, 1, n_per_cycle=60, config=I.TSIT5_SOLVER)
    # equal up to the solver's rounding (the two add the same force in another order)
    assert np.max(np.abs(np.asarray(a.x2 - b.x2))) < 1e-10
    ref = I.simulate(IDM(P), WAVE, 1, n_per_cycle=60, config=I.TSIT5_SOLVER)
    assert np.max(np.abs(np.asarray(a.x2 - ref.x2))) > 1e-8  # it did act


def test_constant_measurement_term_offsets_the_reading_only(base):
    tr = I.simulate(
        IDM(P, [_constant(_term("measurement"), 2e-8)]),
        WAVE,
        1,
        n_per_cycle=60,
        config=I.TSIT5_SOLVER,
    )
    np.testing.assert_allclose(np.asarray(tr.x - tr.x1), 2e-8, rtol=1e-12)
    assert np.max(np.abs(np.asarray(tr.x1 - base.x1))) == 0.0


def test_stlsq_recovers_a_quadratic_drag_among_distractors():
    rng = np.random.default_rng(0)
    v = rng.uniform(-0.03, 0.03, 4000)
    x = rng.uniform(0, 2e-6, 4000)
    f = -3e3 * v * np.abs(v) + 1e-3
    cols = {
        "1": np.ones_like(v),
        "v": v,
        "v|v|": v * np.abs(v),
        "sign(v)": np.tanh(v / 1e-3),
        "|v|": np.abs(v),
        "x1": x,
    }
    coefs, r2 = stlsq(cols, f)
    assert set(coefs) == {"1", "v|v|"}
    assert coefs["v|v|"] == pytest.approx(-3e3, rel=1e-6)
    assert r2 > 0.999


def test_spectrum_tells_a_drive_periodic_term_from_a_drift():
    t = np.arange(0, 9e-3, 4e-5)
    _, _, share, f = spectrum(t, np.sin(2 * np.pi * 333.3333 * t) ** 3, 333.3333)
    assert share > 0.9 and f == pytest.approx(333.3, rel=0.15)
    _, _, share2, _ = spectrum(t, t**2, 333.3333)
    assert share2 < 0.3


def _regress_term(term, U, target, steps=400):
    """Fit the term's MLP to a target function of its inputs (no ODE: a quick check)."""
    import optax

    opt = optax.adam(3e-2)
    w = term.weights
    st = opt.init(w)

    def loss(w):
        t = eqx.tree_at(lambda q: q.weights, term, w)
        f = jax.vmap(t.value)(U) / term.out_scale
        return jnp.mean((f - target / term.out_scale) ** 2)

    @jax.jit
    def step(w, st):
        g = jax.grad(loss)(w)
        up, st = opt.update(g, st)
        return optax.apply_updates(w, up), st

    for _ in range(steps):
        w, st = step(w, st)
    return eqx.tree_at(lambda q: q.weights, term, w)


def test_describe_names_a_velocity_squared_force_and_its_size(tmp_path):
    rec = I.synth.measure(IDM(P), WAVE, 2, fs=25e3, noise=0.0, quantum=0.0, name="r.csv")
    tr = I.simulate(IDM(P), WAVE, 2, ts=rec.t)
    from idm_jax.neural._describe import term_along
    from idm_jax.neural._term import input_stats

    c, s = input_stats("main_force", [(tr, P)], float(rec.t[-1]))
    term = make_term("main_force", c, s)
    U, _, _, _ = term_along(IDM(P, [term]), term, [rec])
    v = U[2]
    term = _regress_term(term, jnp.asarray(U.T), jnp.asarray(-2e3 * v * np.abs(v)))

    class Fit:  # what describe() reads of a NeuralFit
        pass

    fit = Fit()
    fit.model, fit.term, fit.rmse_train, fit.rmse_heldout = IDM(P, [term]), term, 1e-9, 1e-9
    d = describe(fit, [rec], plot_path=tmp_path / "term.png")
    assert d["dependence"] == "velocity"
    # (the input shares are not asserted: along one trajectory v1 and dV/dt are
    # correlated and the regression may lean on either; the symbolic fit decides)
    assert sum(d["inputs"].values()) == pytest.approx(1.0, abs=1e-3)
    assert "v|v|" in d["terms"] and "square of its velocity" in d["verdict"]
    assert (tmp_path / "term.png").stat().st_size > 1000
    json.dumps(d)  # the learned section is JSON


def test_concealed_case_is_blind_and_holds_out_the_last_recording(tmp_path):
    truth = make_unmodelled_case(tmp_path / "c", "d33_drift", seed=3)
    text = (tmp_path / "c" / "case.json").read_text()
    assert "d33_drift" not in text and "kappa" not in text
    case = io.read_case(tmp_path / "c")
    train, held = split_heldout(case.recordings)
    assert [r.name for r in held] == [truth["heldout"]]
    assert len(train) == 2 and truth["dependence"] == "time_drift"


def test_unknown_placement_and_missing_stepping_data_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="placement"):
        make_term("on_the_moon", [0.0], [1.0])
    rec = I.synth.measure(IDM(P), WAVE, 1, fs=25e3, experiment="fixed_body", name="f.csv")
    with pytest.raises(I.neural.NeuralError, match="stepping"):
        split_heldout([rec])


def test_rig_learned_stroke_closes_an_asymmetry_bouc_wen_cannot():
    # a quasi-static rig (1 Hz) whose stroke has a quadratic (asymmetric) part
    t = np.arange(0, 6.0, 2e-3)
    V = 100 * np.sin(2 * np.pi * t)
    h = np.zeros_like(V)
    d33, a, b, g = 1.2e-7, 0.2, 0.02, 0.01
    for i in range(1, V.size):
        dV = V[i] - V[i - 1]
        h[i] = h[i - 1] + a * d33 * dV - b * abs(dV) * h[i - 1] - g * dV * abs(h[i - 1])
    rng = np.random.default_rng(1)
    x = d33 * V - h + 4e-7 * (V / 100) ** 2 + 5e-9 * rng.standard_normal(V.size)
    rec = io.Recording(t=t, V=V, x=x, name="rig.csv", experiment="fixed_body")
    out = close_gap_rig(rec, (0.0, 3.0))
    L = out["learned"]
    assert L["baseline_rmse_heldout"] > 5 * 5e-9
    assert L["rmse_heldout"] < 1.5 * 5e-9 * 1.5
    assert L["dependence"] == "asymmetry" and L["asymmetry_share"] > 0.5
    # the learned stroke holds nothing along 1 and V on the fit window (x0, d33 carry it)
    t_, V_, rate, slow, h_, _ = out["data"]
    fit = t_ < 3.0
    U = np.stack([V_, rate, h_, slow], axis=1)[fit]
    S = np.asarray(jax.vmap(out["fit"].term.value)(jnp.asarray(U)))
    A = np.stack([np.ones(fit.sum()), V_[fit]], axis=1)
    along = A @ np.linalg.lstsq(A, S, rcond=None)[0]
    assert np.std(S) > 1e-8 and np.sqrt(np.mean(along**2)) < 1e-6 * np.std(S)
    # and the refit with the term moves Bouc-Wen towards the truth
    assert abs(L["params"]["alpha"] - a) < abs(L["baseline_params"]["alpha"] - a)


def test_held_out_error_chooses_the_placement_and_bic_breaks_near_ties():
    from types import SimpleNamespace as F

    from idm_jax.neural._fit import HELDOUT_TIE, choose

    a = F(placement="weight_force", rmse_heldout=4.60e-9, bic=-100.0)
    b = F(placement="measurement", rmse_heldout=4.56e-9, bic=-90.0)  # 0.9 % lower, worse BIC
    c = F(placement="stroke", rmse_heldout=6.1e-9, bic=-200.0)  # best BIC, far worse held out
    assert 4.60 / 4.56 - 1 < HELDOUT_TIE
    assert choose([a, b, c]).placement == "weight_force"
    # a clear held-out winner wins whatever its BIC
    b.rmse_heldout = 4.0e-9
    assert choose([a, b, c]).placement == "measurement"
    # without held-out data: the lowest BIC
    assert choose([a, b, c], heldout=False).placement == "stroke"
    assert choose([]) is None
