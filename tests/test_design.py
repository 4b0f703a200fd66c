"""Waveform design: the objective's gradient, the optimiser, the constraints, the CLI."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import idm_jax as I
from idm_jax import design as D, waveforms as W
from idm_jax.cli import main as cli_main

NO_HYST = I.IDMParams(alpha=0.0, beta=0.0, gamma=0.0)
# One tolerance for the AD gradient and the finite differences: the adaptive mesh
# moves with the parameters, so FD of a loosely solved objective is noise (at 1e-6 FD
# is off by a factor 2 while the AD gradient is already within 1 %).
TIGHT = I.SolverConfig(rtol=1e-9, atol=1e-9)
CYC, SKIP = 2, 1


@pytest.fixture(scope="module")
def se_family():
    cons = D.Constraints(v_limit=100.0)
    return D.SuperellipseFamily(
        constraints=cons, direction="forward", fixed=("V_max",), start=(2.0, 1 / 6, 100.0, 3e-3)
    )


def test_objective_gradient_matches_central_differences(se_family):
    theta = se_family.init()
    (loss, (v, ok)), g = D.objective_and_grad(theta, se_family, NO_HYST, CYC, SKIP, TIGHT)
    assert bool(ok) and float(v) > 0  # the ellipse drives forward
    for name, h in (("p", 2e-3), ("rise", 2e-3)):
        tp = {**theta, name: theta[name] + h}
        tm = {**theta, name: theta[name] - h}
        lp = float(D.objective(tp, se_family, NO_HYST, CYC, SKIP, TIGHT)[0])
        lm = float(D.objective(tm, se_family, NO_HYST, CYC, SKIP, TIGHT)[0])
        fd = (lp - lm) / (2 * h)
        ad = float(g[name])
        assert abs(fd) > 1e-4, "the objective must depend on the shape parameter"
        # AD (forward-mode sensitivities) vs FD of the converged solution: measured
        # 3-5 % apart, from the friction law's |v1| kink crossed inside RK steps (the
        # gap shrinks with the step size; see docs/design.md)
        assert ad == pytest.approx(fd, rel=0.08), (name, ad, fd)
    # V_max is fixed in this family: no gradient flows to it.
    assert float(g["V_max"]) == 0.0


def test_optimizer_improves_the_ellipse(se_family):
    res = D.optimize(
        se_family, NO_HYST, steps=4, learning_rate=0.1, cycles=CYC, skip=SKIP, config=TIGHT
    )
    v0 = res.history[0]["mean_velocity"]
    assert v0 == pytest.approx(res.start_velocity)
    assert res.best_velocity > v0 * 1.01  # at least 1 % faster than the paper's ellipse
    assert se_family.constraints.check(res.waveform)["ok"]


def _random_theta(family, rng, scale=4.0):
    th = family.init()
    return {
        k: jnp.asarray(np.asarray(v) + scale * rng.standard_normal(np.shape(v)))
        for k, v in th.items()
    }


@pytest.mark.parametrize(
    "cons",
    [
        D.Constraints(),
        D.Constraints(v_limit=120.0, v_min=-30.0, slew_limit=1.5e5),
        D.Constraints(v_limit=80.0, v_min=10.0, slew_limit=4e4, period=None),
    ],
)
def test_freeform_waveforms_never_violate_the_constraints(cons):
    fam = D.FreeformFamily(constraints=cons, direction="forward", K=12)
    rng = np.random.default_rng(0)
    for _ in range(6):
        th = _random_theta(fam, rng)
        w = fam.waveform(th)
        chk = cons.check(w, n=40001)
        assert chk["ok"], chk
        # and it uses its range: the lower bound is reached (the normalisation)
        assert chk["V_min"] == pytest.approx(cons.v_min, abs=1e-6 * cons.v_limit)


@pytest.mark.parametrize(
    "cons",
    [
        D.Constraints(v_limit=150.0),
        D.Constraints(v_limit=150.0, slew_limit=1e5, period=None),
    ],
)
def test_superellipse_waveforms_never_violate_the_constraints(cons):
    with pytest.warns(UserWarning) if cons.slew_limit else _nullcontext():
        fam = D.make_family("superellipse", "backward", cons)
    rng = np.random.default_rng(1)
    for _ in range(8):
        w = fam.waveform(_random_theta(fam, rng))
        chk = cons.check(w)
        assert chk["ok"], chk
        if cons.slew_limit:
            assert float(w.p) == 1.0  # only triangles have a finite slope everywhere
            assert chk["slew_max"] <= cons.slew_limit * (1 + 1e-9)


class _nullcontext:
    def __enter__(self):
        return self

    def __exit__(self, *a):
        return False


def test_constraint_check_flags_a_vertical_superellipse():
    chk = D.Constraints(slew_limit=1e6).check(W.ellipse())
    assert math.isinf(chk["slew_max"]) and not chk["ok"]


def test_bad_constraints_are_refused():
    with pytest.raises(D.DesignError, match="amplifier"):
        D.Constraints(v_limit=300.0)
    with pytest.raises(D.DesignError, match="v_min"):
        D.Constraints(v_limit=100.0, v_min=100.0)
    with pytest.raises(D.DesignError, match="freeform"):
        D.make_family("superellipse", "forward", D.Constraints(v_min=5.0))


def test_fourier_fit_reproduces_the_ellipse_in_the_mean():
    e = W.ellipse()
    f = I.fourier_fit(e, 32)
    t = np.linspace(0, 3e-3, 3001)
    err = np.asarray(f.voltage(t)) - np.asarray(e.voltage(t))
    assert np.sqrt(np.mean(err**2)) < 1.5  # V, the kink and the vertical end smoothed
    assert float(f.voltage(0.0)) == pytest.approx(float(f.voltage(3e-3)))  # periodic
    # dV/dt is the analytic derivative
    g = jax.grad(lambda s: f.voltage(s))(1.1e-3)
    assert float(g) == pytest.approx(float(f.derivatives(1.1e-3, 1)), rel=1e-10)


def test_optimize_waveform_csv_replays_the_reported_step(tmp_path, capsys):
    wave, rep = tmp_path / "wave.csv", tmp_path / "opt.json"
    args = [
        "optimize-waveform",
        "--direction",
        "forward",
        "--family",
        "superellipse",
        "--amplitude-limit",
        "100",
        "--steps",
        "1",
        "--cycles",
        "2",
        "--skip",
        "1",
        "--final-cycles",
        "3",
        "--set",
        "alpha=0",
        "--out",
        str(wave),
        "--report",
        str(rep),
    ]
    assert cli_main(args) == 0
    assert "iter   1/1" in capsys.readouterr().out  # progress is shown
    report = json.loads(rep.read_text())
    assert len(report["objective_history"]) == 2
    assert report["constraint_check"]["ok"]
    # the same command again refuses to overwrite
    assert cli_main(args) == 2
    out = tmp_path / "sim.csv"
    assert (
        cli_main(
            [
                "simulate",
                "--waveform-file",
                str(wave),
                "--cycles",
                "3",
                "--set",
                "alpha=0",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    d = np.genfromtxt(out, delimiter=",", names=True)
    T = d["t"][-1] / 3
    x1 = np.interp(np.array([1, 3]) * T, d["t"], d["x1"])
    step = (x1[1] - x1[0]) / 2
    fin = report["final"]
    assert (fin["cycles"], fin["skip"]) == (3, 1)
    assert step == pytest.approx(fin["step_per_cycle_replayed"], rel=1e-6)
    assert step == pytest.approx(fin["step_per_cycle"], rel=2e-3)
    V = np.genfromtxt(wave, delimiter=",", names=True)["V"]
    assert V.max() <= 100.0 + 1e-9 and V.min() >= -1e-9


@pytest.mark.slow
def test_freeform_gradient_matches_central_differences():
    cons = D.Constraints(v_limit=100.0)
    fam = D.FreeformFamily(constraints=cons, direction="forward", K=8, span=100.0)
    theta = fam.init()
    (_, (v, ok)), g = D.objective_and_grad(theta, fam, NO_HYST, CYC, SKIP, TIGHT)
    rng = np.random.default_rng(3)
    u = {k: jnp.asarray(rng.standard_normal(np.shape(x))) for k, x in theta.items()}
    u["amp"] = jnp.asarray(0.0)
    h = 1e-3

    def at(s):
        return float(
            D.objective(
                {k: theta[k] + s * h * u[k] for k in theta}, fam, NO_HYST, CYC, SKIP, TIGHT
            )[0]
        )

    lp, lm = at(1.0), at(-1.0)
    ad = sum(float(jnp.vdot(g[k], u[k])) for k in theta)
    assert ad == pytest.approx((lp - lm) / (2 * h), rel=0.08)


@pytest.mark.slow
def test_robust_objective_is_the_batch_mean(se_family):
    batch = D.sample_params(NO_HYST, n=3, seed=0)
    theta = se_family.init()
    lb = float(D.objective(theta, se_family, batch, CYC, SKIP, TIGHT)[0])
    singles = [
        float(
            D.objective(theta, se_family, jax.tree.map(lambda x: x[i], batch), CYC, SKIP, TIGHT)[0]
        )
        for i in range(3)
    ]
    assert lb == pytest.approx(np.mean(singles), rel=1e-6)
    assert np.std(singles) > 0  # the friction spread changes the velocity
