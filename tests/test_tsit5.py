"""UnrolledTsit5, UnrolledDopri5, UnrolledDopri8 (idm_jax._unrolled): diffrax's pairs with
their stages as straight-line code.

Checked against diffrax.Tsit5 (same steps: same numbers to rounding), against closed
forms (5th order, FSAL refreshed after a jump of the right-hand side), and on the IDM.
"""

import dataclasses

import diffrax
import jax.numpy as jnp
import numpy as np
import pytest

import idm_jax as I
from idm_jax import UnrolledTsit5


def _solve(solver, f, t1, y0, *, dt0=None, controller=None, ts=None):
    return diffrax.diffeqsolve(
        diffrax.ODETerm(f),
        solver,
        t0=0.0,
        t1=t1,
        dt0=dt0,
        y0=jnp.asarray(y0),
        stepsize_controller=controller or diffrax.ConstantStepSize(),
        saveat=diffrax.SaveAt(ts=ts) if ts is not None else diffrax.SaveAt(t1=True),
        max_steps=100_000,
    )


def _forced(t, y, args):
    return jnp.stack([y[1], -y[0] - 0.1 * y[1] + jnp.sin(2.0 * t)])


def test_same_steps_as_diffrax_tsit5_to_rounding():
    ts = jnp.linspace(0.0, 5.0, 37)
    a = _solve(UnrolledTsit5(), _forced, 5.0, [1.0, 0.0], dt0=0.05, ts=ts).ys
    b = _solve(diffrax.Tsit5(), _forced, 5.0, [1.0, 0.0], dt0=0.05, ts=ts).ys
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-13)


def test_fifth_order_on_a_closed_form():
    # y' = -y + cos t, y(0) = 0: y = (sin t + cos t - e^-t) / 2
    f = lambda t, y, args: -y + jnp.cos(t)  # noqa: E731
    exact = (np.sin(3.0) + np.cos(3.0) - np.exp(-3.0)) / 2
    hs = np.array([0.2, 0.1, 0.05])
    err = np.array(
        [abs(float(_solve(UnrolledTsit5(), f, 3.0, 0.0, dt0=h).ys[-1]) - exact) for h in hs]
    )
    order = np.polyfit(np.log(hs), np.log(err), 1)[0]
    assert 4.5 < order < 6.0, (order, err)
    ref = abs(float(_solve(diffrax.Tsit5(), f, 3.0, 0.0, dt0=0.1).ys[-1]) - exact)
    assert err[1] == pytest.approx(ref, rel=1e-3)  # the same method's error


def test_fsal_value_is_refreshed_after_a_jump():
    # the right-hand side jumps from 1 to 3 at t = 1: a stale first stage after the jump
    # would integrate the old slope over part of the next step
    f = lambda t, y, args: jnp.where(t < 1.0, 1.0, 3.0) * jnp.ones_like(y)  # noqa: E731
    ctrl = diffrax.ClipStepSizeController(
        diffrax.PIDController(rtol=1e-8, atol=1e-8), jump_ts=jnp.array([1.0])
    )
    y = _solve(UnrolledTsit5(), f, 2.0, [0.0], controller=ctrl).ys[-1, 0]
    assert float(y) == pytest.approx(4.0, abs=1e-12)


def test_idm_solution_matches_diffrax_tsit5_and_vmaps():
    m, w = (
        I.IDM(I.IDMParams(alpha=0.1, beta=0.06, gamma=-0.06)),
        I.waveforms.ellipse("forward", 100.0),
    )
    fast = dataclasses.replace(I.TSIT5_SOLVER, solver=UnrolledTsit5())
    a = I.simulate(m, w, 2, n_per_cycle=40, config=fast)
    b = I.simulate(m, w, 2, n_per_cycle=40, config=I.TSIT5_SOLVER)  # diffrax.Tsit5
    # the adaptive mesh follows the last bits of the sums: pm, far below the 1 nm budget
    assert np.max(np.abs(np.asarray(a.x1 - b.x1))) < 5e-11
    assert abs(int(a.num_steps) - int(b.num_steps)) < 0.02 * int(b.num_steps)
    # vmapped over two parameter sets = each alone (the FSAL refresh is per lane)
    ps = I.stack(
        [I.IDM(I.IDMParams(alpha=0.1, beta=0.06, gamma=-0.06, sigma0=s)) for s in (0.8e6, 1.2e6)]
    )
    ws = I.stack([w, w])
    batch = I.simulate_batch(ps, ws, 2, config=fast)
    for i, s in enumerate((0.8e6, 1.2e6)):
        one = I.simulate_final(
            I.IDM(I.IDMParams(alpha=0.1, beta=0.06, gamma=-0.06, sigma0=s)), w, 2, config=fast
        )
        assert float(jnp.abs(batch.x1[i, -1] - one.x1[-1])) < 1e-11


@pytest.mark.parametrize(
    "unrolled, rolled", [(I.UnrolledDopri5, diffrax.Dopri5), (I.UnrolledDopri8, diffrax.Dopri8)]
)
def test_unrolled_dormand_prince_pairs_take_diffraxs_steps(unrolled, rolled):
    # adaptive, with dense output at save times between the steps: the same steps, the
    # same interpolant, the same numbers to rounding
    ts = jnp.linspace(0.0, 5.0, 37)
    ctrl = diffrax.PIDController(rtol=1e-7, atol=1e-7)
    a = _solve(unrolled(), _forced, 5.0, [1.0, 0.0], ts=ts, controller=ctrl)
    b = _solve(rolled(), _forced, 5.0, [1.0, 0.0], ts=ts, controller=ctrl)
    assert int(a.stats["num_steps"]) == int(b.stats["num_steps"])
    # the interpolant: to rounding amplified by Dopri8's large dense-output coefficients
    np.testing.assert_allclose(np.asarray(a.ys), np.asarray(b.ys), rtol=0, atol=5e-12)
    a1 = _solve(unrolled(), _forced, 5.0, [1.0, 0.0], controller=ctrl).ys
    b1 = _solve(rolled(), _forced, 5.0, [1.0, 0.0], controller=ctrl).ys
    np.testing.assert_allclose(np.asarray(a1), np.asarray(b1), rtol=0, atol=1e-13)
    # fixed steps on a closed form: the same method's error as diffrax's
    f = lambda t, y, args: -y + jnp.cos(t)  # noqa: E731
    exact = (np.sin(3.0) + np.cos(3.0) - np.exp(-3.0)) / 2
    errs = []
    for h in (1.0, 0.5):
        eu = abs(float(_solve(unrolled(), f, 3.0, 0.0, dt0=h).ys[-1]) - exact)
        er = abs(float(_solve(rolled(), f, 3.0, 0.0, dt0=h).ys[-1]) - exact)
        assert eu == pytest.approx(er, rel=1e-2, abs=1e-14)
        errs.append(eu)
    assert errs[1] < errs[0] / 2**5  # at least fifth order


def test_unrolled_dopri5_on_the_idm_matches_diffrax():
    m, w = (
        I.IDM(I.IDMParams(alpha=0.1, beta=0.06, gamma=-0.06)),
        I.waveforms.ellipse("forward", 100.0),
    )
    kw = dict(rtol=1e-6, atol=1e-6, pcoeff=0.4, icoeff=0.3)
    a = I.simulate_final(m, w, 2, config=I.SolverConfig(solver=I.UnrolledDopri5(), **kw))
    b = I.simulate_final(m, w, 2, config=I.SolverConfig(solver=diffrax.Dopri5(), **kw))
    # the adaptive mesh follows the last bits of the sums (see test_loop.py): pm
    assert abs(float(a.x1[-1] - b.x1[-1])) < 1e-10
    assert abs(int(a.num_steps) - int(b.num_steps)) < 0.06 * int(b.num_steps)
