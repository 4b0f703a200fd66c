"""The superellipse drive's lean evaluation (waveforms._fall_with_rates) against an
independent, straightforward numpy evaluation of the superellipse of docs/model.md in phase time,
and its derivatives at the segment ends (finite, also w.r.t. p, V_max, T, t_r)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from idm_jax import waveforms as W

T, TR, VMAX = 3e-3, 5e-4, 100.0
RHO = W.FAST_PHASE
PS = (1.0, 1.0001, 1.5, 2.0, 3.0, 5.0, 0.7)


def numpy_drive(tau, p, direction):
    """(t, dt/dtau, V, dV/dtau) from docs/model.md, written out directly (no shared code)."""
    k = np.floor(tau)
    phi = tau - k
    a = T - TR
    if direction == "forward":
        fast = phi < RHO
        sig = np.clip((phi - RHO) / (1 - RHO), 0.0, 1.0)
    else:
        fast = phi >= 1 - RHO
        sig = np.clip(phi / (1 - RHO), 0.0, 1.0)
    with np.errstate(all="ignore"):
        if p >= 1:  # s = 1 - u, u = (1 - sigma)^p; 1 - s^p without cancellation
            u = (1 - sig) ** p
            s = 1 - u
            ds = p * (1 - sig) ** (p - 1)
            G = -np.expm1(p * np.log1p(-u))
        else:  # s = sigma^(1/p), so 1 - s^p = 1 - sigma
            s = sig ** (1 / p)
            ds = sig ** (1 / p - 1) / p
            G = 1 - sig
        F = G ** (1 / p)
        dF = -(s ** (p - 1)) * G ** (1 / p - 1) * ds
    if direction == "forward":
        psi = phi / RHO
        t = np.where(fast, k * T + TR * psi, k * T + TR + a * s)
        V = np.where(fast, VMAX * psi, VMAX * F)
        dV = np.where(fast, VMAX / RHO, VMAX * dF / (1 - RHO))
    else:
        psi = (phi - (1 - RHO)) / RHO
        t = np.where(fast, k * T + a + TR * psi, k * T + a * s)
        V = np.where(fast, VMAX * (1 - psi), VMAX * (1 - F))
        dV = np.where(fast, -VMAX / RHO, -VMAX * dF / (1 - RHO))
    dt = np.where(fast, TR / RHO, a * ds / (1 - RHO))
    return t, dt, V, dV


def _f(direction):
    def f(th, tau):
        w = W.Superellipse(V_max=th[1], T=th[2], t_r=th[3], p=th[0], direction=direction)
        return jnp.stack(w.drive(tau))

    return f


@pytest.fixture(scope="module")
def fns():
    out = {}
    for d in ("forward", "backward"):
        f = _f(d)
        out[d] = dict(
            val=jax.jit(jax.vmap(f, in_axes=(None, 0))),
            jac=jax.jit(jax.vmap(jax.jacfwd(f, argnums=(0, 1)), in_axes=(None, 0))),
            grad=jax.jit(
                jax.vmap(
                    jax.grad(lambda th, x, f=f: jnp.sum(f(th, x)), argnums=(0, 1)),
                    in_axes=(None, 0),
                )
            ),
        )
    return out


def _theta(p):
    return jnp.array([p, VMAX, T, TR])


CORNERS = np.array([0.0, RHO, 1 - RHO, 1.0, 1 + RHO, 2 - RHO])


@pytest.mark.parametrize("direction", ["forward", "backward"])
@pytest.mark.parametrize("p", PS)
def test_drive_matches_a_straightforward_numpy_superellipse(fns, p, direction):
    tau = np.linspace(0.0, 2.0, 4001)[:-1]
    got = np.asarray(fns[direction]["val"](_theta(p), tau))
    ref = numpy_drive(tau, p, direction)
    # the rates: numpy's closed form is 0 * inf at the segment ends, compare inside
    phi = tau % 1.0
    sig = (phi - RHO) / (1 - RHO) if direction == "forward" else phi / (1 - RHO)
    inner = (sig > 1e-3) & (sig < 1 - 1e-3) | ((sig < 0) | (sig > 1))
    for i, (name, atol) in enumerate([("t", 1e-18), ("dt", 1e-15), ("V", 1e-11), ("dV", 1e-9)]):
        mask = inner if i in (1, 3) else np.ones_like(inner)
        np.testing.assert_allclose(
            got[mask, i],
            ref[i][mask],
            rtol=1e-11,
            atol=atol,
            err_msg=f"{name}, p = {p}, {direction}",
        )
        assert np.all(np.isfinite(got[:, i]))


@pytest.mark.parametrize("direction", ["forward", "backward"])
@pytest.mark.parametrize("p", PS)
def test_exact_corners(fns, p, direction):
    got = np.asarray(fns[direction]["val"](_theta(p), CORNERS))
    if direction == "forward":  # kinks at t = kT, kT + t_r; V = 0, then V_max
        t_ref = [0.0, TR, np.nan, T, T + TR, np.nan]  # (1 - RHO: not a corner)
        V_ref = [0.0, VMAX, np.nan, 0.0, VMAX, np.nan]
    else:  # kinks at t = kT, kT + T - t_r; V = 0, then V_max
        t_ref = [0.0, np.nan, T - TR, T, np.nan, 2 * T - TR]  # (RHO: not a corner)
        V_ref = [0.0, np.nan, VMAX, 0.0, np.nan, VMAX]
    t, V = got[:, 0], got[:, 2]
    m = np.isfinite(t_ref)
    np.testing.assert_allclose(t[m], np.asarray(t_ref)[m], rtol=1e-15, atol=1e-19)
    m = np.isfinite(V_ref)
    np.testing.assert_allclose(V[m], np.asarray(V_ref)[m], rtol=0, atol=1e-12)


@pytest.mark.parametrize("direction", ["forward", "backward"])
@pytest.mark.parametrize("p", (1.0, 1.0001, 2.0, 5.0, 0.7))
def test_derivatives_are_finite_at_and_next_to_every_segment_end(fns, p, direction):
    eps = np.array([0.0, 1e-15, 1e-12, 1e-9])
    tau = np.concatenate(
        [
            CORNERS,
            np.nextafter(CORNERS, 3.0),
            np.nextafter(CORNERS[1:], -1.0),
            (CORNERS[:, None] + eps[None, 1:]).ravel(),
            (CORNERS[1:, None] - eps[None, 1:]).ravel(),
        ]
    )
    th = _theta(p)
    jth, jtau = fns[direction]["jac"](th, tau)
    gth, gtau = fns[direction]["grad"](th, tau)
    for x in (jth, jtau, gth, gtau):
        assert np.all(np.isfinite(np.asarray(x))), f"non-finite derivative, p = {p}, {direction}"


@pytest.mark.parametrize("direction", ["forward", "backward"])
@pytest.mark.parametrize("p", (1.0001, 1.5, 2.0, 3.0, 0.7))
def test_parameter_derivatives_match_finite_differences_of_numpy(fns, p, direction):
    # inside the fall, d(t, dt, V, dV)/dp by jacfwd against central differences of numpy
    tau = np.linspace(0.0, 1.0, 41)[1:-1]
    phi = tau % 1.0
    sig = (phi - RHO) / (1 - RHO) if direction == "forward" else phi / (1 - RHO)
    tau = tau[(sig > 0.05) & (sig < 0.95)]
    jth, _ = fns[direction]["jac"](_theta(p), tau)
    d_p = np.asarray(jth)[:, :, 0]
    h = 1e-6 * p
    fd = (
        np.stack(numpy_drive(tau, p + h, direction), 1)
        - np.stack(numpy_drive(tau, p - h, direction), 1)
    ) / (2 * h)
    scale = np.max(np.abs(fd), axis=0)
    np.testing.assert_allclose(d_p, fd, rtol=1e-6, atol=1e-7 * np.max(scale))
