"""Reverse-mode gradients through an adaptive diffrax solve: a minimal reproducer.

    python scripts/diffrax_adaptive_grad.py [--rtol 1e-8] [--skip-toy]

Compares three derivatives of the same adaptive Tsit5 solve (PID step-size control):

- ``jax.grad`` through ``diffrax.RecursiveCheckpointAdjoint()`` (diffrax's default
  reverse mode),
- ``jax.jacfwd`` through ``diffrax.ForwardMode()``,
- central finite differences of the solution, at a tight tolerance (the reference),

first on a toy scalar ODE, then on the IDM (d x1 / d t_r after one triangle cycle),
and prints each with its relative error. With diffrax 0.7.2 the toy's three agree; on
the IDM the reverse-mode gradient is off by tens of percent or more while forward
mode is within 1 %. Storing every step instead of recomputing them
(``RecursiveCheckpointAdjoint(checkpoints=max_steps)``) brings the reverse-mode
gradient back to forward mode's, which points at the recomputation of steps in the
recursive checkpointing on a model whose step acceptance flips on last-bit changes.
Upstream: patrick-kidger/diffrax issue 499, "Incorrect gradient in toy adaptive ODE".
See docs/performance.md ("Gradients").
"""

from __future__ import annotations

import argparse

import diffrax
import jax
import jax.numpy as jnp

import idm_jax as I
from idm_jax import waveforms

jax.config.update("jax_enable_x64", True)


def toy_solve(theta, adjoint, rtol):
    """y' = -theta y + sin(3 t) y^2, y(0) = 0.5, on [0, 5]: y(5)."""

    def f(t, y, a):
        return -a * y + jnp.sin(3.0 * t) * y**2

    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(f),
        diffrax.Tsit5(),
        0.0,
        5.0,
        None,
        jnp.asarray(0.5),
        args=theta,
        stepsize_controller=diffrax.PIDController(rtol=rtol, atol=rtol),
        adjoint=adjoint,
        max_steps=100_000,
        saveat=diffrax.SaveAt(t1=True),
    )
    return sol.ys[-1]


IDM_MAX_STEPS = 8000  # one 3 ms cycle takes ~1500 steps at rtol 1e-8


def idm_x1(t_r, adjoint, rtol):
    """x1 [m] after one forward triangle cycle (100 V, 3 ms) with rise time t_r [s]."""
    cfg = I.SolverConfig(
        solver=diffrax.Tsit5(), rtol=rtol, atol=rtol, adjoint=adjoint, max_steps=IDM_MAX_STEPS
    )
    return I.simulate_final(I.IDMParams(), waveforms.triangle(t_r=t_r), 1, config=cfg).x1[-1]


def derivatives(fn, x0, h, rtol, rtol_ref, extra=()):
    """(name, value) pairs: reverse, forward, extra reverse variants, FD reference."""
    out = [
        (
            "jax.grad, RecursiveCheckpointAdjoint()",
            jax.grad(lambda a: fn(a, diffrax.RecursiveCheckpointAdjoint(), rtol))(x0),
        ),
        ("jax.jacfwd, ForwardMode()", jax.jacfwd(lambda a: fn(a, diffrax.ForwardMode(), rtol))(x0)),
    ]
    for name, adjoint in extra:
        out.append((name, jax.grad(lambda a: fn(a, adjoint, rtol))(x0)))
    fm = diffrax.ForwardMode()
    fd = (fn(x0 + h, fm, rtol_ref) - fn(x0 - h, fm, rtol_ref)) / (2 * h)
    out.append((f"central differences (h = {h:g}, rtol {rtol_ref:g})", fd))
    return [(n, float(v)) for n, v in out]


def show(title, rows):
    ref = rows[-1][1]
    print(title)
    for name, v in rows:
        rel = abs(v - ref) / abs(ref)
        print(f"  {name:58s} {v: .6e}   rel. error {rel:.1e}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rtol", type=float, default=1e-8, help="rtol = atol of the solves")
    ap.add_argument("--skip-toy", action="store_true")
    a = ap.parse_args(argv)
    print(f"diffrax {diffrax.__version__}, jax {jax.__version__}")
    if not a.skip_toy:
        show(
            f"toy: d y(5) / d theta at theta = 1.3, Tsit5 + PID, rtol {a.rtol:g}",
            derivatives(toy_solve, 1.3, 1e-5, a.rtol, 1e-12),
        )
    extra = [
        (
            "jax.grad, RecursiveCheckpointAdjoint(checkpoints=max_steps)",
            diffrax.RecursiveCheckpointAdjoint(checkpoints=IDM_MAX_STEPS),
        )
    ]
    show(
        f"IDM: d x1 / d t_r after one triangle cycle, Tsit5 + PID, rtol {a.rtol:g}",
        derivatives(idm_x1, 5e-4, 1e-8, a.rtol, 1e-11, extra),
    )


if __name__ == "__main__":
    main()
