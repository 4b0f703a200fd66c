"""idm_jax._loop.integrate: diffrax's steps, saved between them.

Checked against ``diffrax.diffeqsolve`` itself (the same steps, the same numbers to
rounding) on a forced oscillator and on the IDM, with the package's solvers and
diffrax's, and on its edges: save times at t0, several in one step, a solve that runs
out of steps, a scalar state, vmap and jvp.
"""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import idm_jax as I
from idm_jax._clip import corner_clip
from idm_jax._loop import integrate


def _forced(t, y, args):
    return jnp.stack([y[1], -y[0] - 0.1 * y[1] + jnp.sin(2.0 * t)])


def _both(solver, f, y0, t0, t1, ts, controller, max_steps=100_000):
    term = diffrax.ODETerm(f)
    ours = integrate(term, solver, controller, t0, t1, y0, ts=ts, max_steps=max_steps)
    sol = diffrax.diffeqsolve(
        term,
        solver,
        t0=t0,
        t1=t1,
        dt0=None,
        y0=jnp.asarray(y0, dtype=float),
        saveat=diffrax.SaveAt(ts=ts) if ts is not None else diffrax.SaveAt(t0=True, t1=True),
        stepsize_controller=controller,
        max_steps=max_steps,
        adjoint=diffrax.ForwardMode(),
        throw=False,
    )
    return ours, (sol.ys, sol.stats["num_steps"], sol.result)


@pytest.mark.parametrize("solver", [diffrax.Tsit5(), I.UnrolledTsit5(), I.UnrolledDopri8()])
def test_same_steps_and_values_as_diffeqsolve(solver):
    # save times at t0, repeated, several within one step, and at t1
    ts = jnp.concatenate([jnp.zeros(2), jnp.linspace(0.0, 5.0, 23), jnp.full(2, 2.5), jnp.ones(1)])
    ts = jnp.sort(ts)
    ctrl = diffrax.PIDController(rtol=1e-6, atol=1e-6, pcoeff=0.4, icoeff=0.3)
    (ys, n, res), (ys_d, n_d, res_d) = _both(solver, _forced, [1.0, 0.0], 0.0, 5.0, ts, ctrl)
    assert int(n) == int(n_d)
    assert res == diffrax.RESULTS.successful and res_d == diffrax.RESULTS.successful
    np.testing.assert_allclose(np.asarray(ys), np.asarray(ys_d), rtol=0, atol=5e-12)
    (yf, nf, _), (yf_d, nf_d, _) = _both(solver, _forced, [1.0, 0.0], 0.0, 5.0, None, ctrl)
    assert int(nf) == int(nf_d) == int(n)
    np.testing.assert_allclose(np.asarray(yf), np.asarray(yf_d), rtol=0, atol=1e-13)


def test_the_idm_with_its_corner_clip_stays_within_picometres_of_diffrax():
    m, w = I.IDM(I.IDMParams(alpha=0.1, beta=0.06, gamma=-0.06)), I.waveforms.ellipse()
    scale = m.state_scale

    def f(tau, u, args):
        return m.rates(tau, u * scale, w.drive(tau)) / scale

    t1 = w.tau_span(3)
    ts = jnp.linspace(0.0, 1.0, 301) * t1
    cfg = I.DEFAULT_SOLVER
    ctrl = corner_clip(
        diffrax.PIDController(rtol=cfg.rtol, atol=cfg.atol, pcoeff=cfg.pcoeff, icoeff=cfg.icoeff),
        w,
        3,
    )
    y0 = m.initial_state() / scale
    (ys, n, _), (ys_d, n_d, _) = _both(cfg.solver, f, y0, 0.0, t1, ts, ctrl)
    # the two programs sum the stages in another order (1e-13 after the first step), and
    # at the stick-slip transitions the controller's accept/reject decisions follow those
    # last bits: the meshes part, the solutions stay within picometres
    assert abs(int(n) - int(n_d)) < 0.05 * int(n_d)
    x1, x1_d = np.asarray(ys[:, 0]) * scale[0], np.asarray(ys_d[:, 0]) * scale[0]
    assert np.max(np.abs(x1 - x1_d)) < 1e-10
    assert np.max(np.abs(x1)) > 1e-6  # a solution that moves: micrometres of travel


def test_out_of_steps_is_reported_and_unsaved_samples_are_inf():
    ctrl = diffrax.PIDController(rtol=1e-10, atol=1e-10)
    ts = jnp.linspace(0.0, 50.0, 11)
    ys, n, res = integrate(
        diffrax.ODETerm(_forced), diffrax.Tsit5(), ctrl, 0.0, 50.0, [1.0, 0.0], ts=ts, max_steps=50
    )
    assert res == diffrax.RESULTS.max_steps_reached
    assert int(n) == 50
    assert np.all(np.isfinite(np.asarray(ys[0]))) and np.all(np.isinf(np.asarray(ys[-1])))


def test_scalar_state_offset_start_vmap_and_jvp():
    # y' = -k y, y(1) = 2: y(t) = 2 exp(-k (t - 1)); a scalar state, t0 = 1
    def solve(k):
        term = diffrax.ODETerm(lambda t, y, args: -args * y)
        ctrl = diffrax.PIDController(rtol=1e-10, atol=1e-10)
        ts = jnp.array([1.0, 1.5, 2.0, 3.0])
        ys, _, _ = integrate(term, diffrax.Tsit5(), ctrl, 1.0, 3.0, 2.0, k, ts=ts, max_steps=4096)
        return ys

    ks = jnp.array([0.5, 1.0, 2.0])
    ys = jax.vmap(solve)(ks)
    exact = 2.0 * np.exp(-np.asarray(ks)[:, None] * (np.array([1.0, 1.5, 2.0, 3.0]) - 1.0))
    np.testing.assert_allclose(np.asarray(ys), exact, rtol=1e-8)
    # forward-mode derivative d y / d k = -(t - 1) y
    dy = jax.jvp(solve, (1.0,), (1.0,))[1]
    np.testing.assert_allclose(
        np.asarray(dy), -(np.array([0.0, 0.5, 1.0, 2.0])) * exact[1], rtol=1e-6, atol=1e-12
    )
