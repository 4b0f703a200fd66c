"""The corner clipping of idm_jax._clip: diffrax's jump_ts clipping at O(1) per step.

PeriodicCornerClip (the default for periodic drives: the next corner computed from the
time) and CornerClipController (a table, for the others) must take exactly the steps
diffrax.ClipStepSizeController takes (same accepted and rejected steps, same solution),
and step over a jump of the right-hand side as it does.
"""

import diffrax
import jax.numpy as jnp
import numpy as np
import pytest

import idm_jax as I
from idm_jax._clip import CornerClipController, PeriodicCornerClip


class _DiffraxClip(I.SolverConfig):
    def controller(self, waveform, cycles):
        return diffrax.ClipStepSizeController(
            diffrax.PIDController(
                rtol=self.rtol,
                atol=self.atol,
                pcoeff=self.pcoeff,
                icoeff=self.icoeff,
                dtmax=self.dtmax,
            ),
            jump_ts=waveform.corners(cycles),
        )


class _TableClip(I.SolverConfig):
    def controller(self, waveform, cycles):
        return CornerClipController(
            diffrax.PIDController(
                rtol=self.rtol,
                atol=self.atol,
                pcoeff=self.pcoeff,
                icoeff=self.icoeff,
                dtmax=self.dtmax,
            ),
            jump_ts=waveform.corners(cycles),
        )


@pytest.mark.parametrize("shape", ["ellipse", "triangle"])
def test_same_steps_and_solution_as_diffrax_clip(shape):
    m = I.IDM(I.IDMParams(alpha=0.1))
    w = getattr(I.waveforms, shape)("backward" if shape == "triangle" else "forward", 100.0)
    kw = dict(rtol=1e-6, atol=1e-6, pcoeff=0.4, icoeff=0.3)
    assert isinstance(I.SolverConfig(**kw).controller(w, 4), PeriodicCornerClip)
    ref = I.simulate_final(m, w, 4, config=_DiffraxClip(**kw))
    for cfg in (I.SolverConfig(**kw), _TableClip(**kw)):
        a = I.simulate_final(m, w, 4, config=cfg)
        assert int(a.num_steps) == int(ref.num_steps)
        np.testing.assert_array_equal(np.asarray(a.x1), np.asarray(ref.x1))


def test_sampled_periodic_drive_steps_onto_every_sample():
    # a periodic sampled drive: its corners repeat with the period (no table)
    t = np.linspace(0.0, 3e-3, 7)
    V = 100.0 * np.array([0.0, 0.6, 1.0, 0.7, 0.4, 0.15, 0.0])
    w = I.waveforms.Sampled(t, V, periodic=True)
    kw = dict(solver=diffrax.Tsit5(), rtol=1e-6, atol=1e-6, pcoeff=0.0, icoeff=1.0)
    m = I.IDM(I.IDMParams(alpha=0.1))
    a = I.simulate_final(m, w, 3, config=I.SolverConfig(**kw))
    b = I.simulate_final(m, w, 3, config=_DiffraxClip(**kw))
    assert int(a.num_steps) == int(b.num_steps)
    np.testing.assert_allclose(np.asarray(a.x1), np.asarray(b.x1), rtol=0, atol=1e-15)


@pytest.mark.parametrize("kind", ["table", "periodic"])
def test_steps_over_a_jump_of_the_right_hand_side(kind):
    # slope 1 before t = 1 and 3 after, corners at 0.5 (no jump there) and 1: y(2) = 4
    f = lambda t, y, args: jnp.where(t < 1.0, 1.0, 3.0) * jnp.ones_like(y)  # noqa: E731
    pid = diffrax.PIDController(rtol=1e-8, atol=1e-8)
    ctrl = (
        CornerClipController(pid, jump_ts=jnp.array([0.5, 1.0]))
        if kind == "table"
        else PeriodicCornerClip(pid, 1.0, [0.0, 0.5])
    )
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(f),
        I.UnrolledTsit5(),
        0.0,
        2.0,
        None,
        jnp.array([0.0]),
        stepsize_controller=ctrl,
    )
    assert float(sol.ys[-1, 0]) == pytest.approx(4.0, abs=1e-12)


def test_refuses_what_it_does_not_implement():
    pid = diffrax.PIDController(rtol=1e-6, atol=1e-6)
    with pytest.raises(ValueError, match="jump_ts"):
        CornerClipController(pid)
    with pytest.raises(ValueError, match="jump_ts only"):
        CornerClipController(pid, jump_ts=[1.0], step_ts=[0.5])


def test_the_guarded_private_helpers_agree_with_their_public_fallbacks():
    # idm_jax._compat: diffrax's/equinox's private helpers, and the local equivalents
    # used if they move; the controllers must step the same with either
    import jax.numpy as jnp

    from idm_jax import _compat as C

    ts = jnp.asarray([0.0, 1e-3, 1.5e-3, 3e-3])
    for x in (0.0, 1e-3, 2.2e-3, -1.0, 3e-3):
        x = jnp.asarray(x)
        assert C.public_nextafter(x) == C.nextafter(x)
        assert C.public_prevbefore(x) == C.prevbefore(x)
        for t0 in (x, C.prevbefore(x), C.nextafter(x)):
            a, b = C.bump_next_t0(t0, ts), C.public_bump_next_t0(t0, ts)
            assert a[0] == b[0] and bool(a[1]) == bool(b[1])
        for i in range(5):
            for pb in (True, False):
                assert C.clip_t(x + 1.0, jnp.asarray(i), ts, pb) == C.public_clip_t(
                    x + 1.0, jnp.asarray(i), ts, pb
                )
    need = jnp.asarray([False, True])
    assert bool(C.unvmap_any(need)) == bool(C.public_unvmap_any(need))
