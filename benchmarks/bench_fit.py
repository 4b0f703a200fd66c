"""Benchmark: N independent fits in one vmapped call vs a Python loop vs scipy.

    python benchmarks/bench_fit.py [--n 64]

The problem: the fixed-body rig (eq. 6), 2 ellipse cycles at 20 kHz (121 samples), 5 nm
sensor noise plus the 10 nm quantum, alpha, beta, gamma free (a different noise draw
per recording). Three ways to fit the same N recordings from the same start:

1. ``idm_jax.fit_batch``: one jitted, vmapped Levenberg-Marquardt call (optimistix),
   forward-mode Jacobians through the ODE solve;
2. a Python loop of ``idm_jax.fit`` (the same compiled LM, one recording at a time);
3. ``scipy.optimize.least_squares`` (method 'lm'), finite-difference Jacobians, the
   residual being the same jitted simulation (``idm_jax.fit.residual_function``).

Compile times are reported apart (each path is warmed up on one recording first).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402

import idm_jax as I  # noqa: E402
from idm_jax import synth  # noqa: E402
from idm_jax.fit import fit, fit_batch, residual_function  # noqa: E402

TRUE = I.IDMParams(alpha=0.5, beta=0.01, gamma=0.002)
START = I.IDMParams(alpha=0.4, beta=0.012, gamma=0.001)
FREE = ("alpha", "beta", "gamma")


def recordings(n):
    return [synth.measure(I.FixedBody(TRUE), I.waveforms.ellipse(), 2, fs=20e3, noise=5e-9,
                          experiment="fixed_body", seed=s, name=f"r{s}.csv") for s in range(n)]


def scipy_fit(rec, fn_jit, info):
    from scipy.optimize import least_squares

    y0 = np.asarray(info.to_y({n: float(getattr(START, n)) for n in FREE}))
    sol = least_squares(lambda y: np.asarray(fn_jit(y, rec)), y0, method="lm",
                        x_scale=1.0, xtol=1e-10, ftol=1e-10)
    return info.to_values(sol.x), sol.nfev


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=64)
    args = ap.parse_args(argv)
    recs = recordings(args.n)
    model = I.FixedBody(START)
    print(f"{args.n} fixed-body recordings, 121 samples each, free {FREE}; "
          f"jax {jax.__version__} on {jax.devices()[0].platform}")

    t0 = time.perf_counter()
    fit(model, recs[:1], FREE)
    c_single = time.perf_counter() - t0
    t0 = time.perf_counter()
    fit_batch(model, [[r] for r in recs[:2]], FREE)
    c_batch = time.perf_counter() - t0

    t0 = time.perf_counter()
    batch = fit_batch(model, [[r] for r in recs], FREE)
    t_batch = time.perf_counter() - t0
    if args.n != 2:  # a new batch size is a new shape: measure its compile apart
        t0 = time.perf_counter()
        batch = fit_batch(model, [[r] for r in recs], FREE)
        t_batch2 = time.perf_counter() - t0
        c_batch_n, t_batch = t_batch - t_batch2, t_batch2
    else:
        c_batch_n = 0.0

    t0 = time.perf_counter()
    loop = [fit(model, [r], FREE) for r in recs]
    t_loop = time.perf_counter() - t0

    fn, y0, info = residual_function(model, recs[:1], FREE)
    base = info.args

    @jax.jit
    def fn_jit(y, x):
        import equinox as eqx

        return fn(y, eqx.tree_at(lambda p: p.xs, base, (x,)))

    xs = [np.asarray(r.x) for r in recs]
    t0 = time.perf_counter()
    fn_jit(y0, xs[0]).block_until_ready()
    c_scipy = time.perf_counter() - t0
    t0 = time.perf_counter()
    sp = [scipy_fit(x, fn_jit, info) for x in xs]
    t_scipy = time.perf_counter() - t0

    diff_loop = max(abs(b.values[n] - l.values[n]) / abs(l.values[n])
                    for b, l in zip(batch, loop) for n in FREE)
    diff_sp = max(abs(s[0][n] - l.values[n]) / max(l.stderr[n], 1e-300)
                  for s, l in zip(sp, loop) for n in FREE)
    print(f"compile: fit {c_single:.1f} s, fit_batch {c_batch:.1f} s (+{c_batch_n:.1f} s for "
          f"batch size {args.n}), scipy residual {c_scipy:.1f} s")
    print(f"vmapped fit_batch : {t_batch:8.2f} s  ({t_batch / args.n * 1e3:.0f} ms per fit)")
    print(f"python loop of fit: {t_loop:8.2f} s  ({t_loop / args.n * 1e3:.0f} ms per fit)")
    print(f"scipy least_squares (FD Jacobian): {t_scipy:8.2f} s  "
          f"({t_scipy / args.n * 1e3:.0f} ms per fit, {np.mean([s[1] for s in sp]):.0f} "
          f"residual evaluations per fit)")
    print(f"ratio loop / vmapped  = {t_loop / t_batch:.2f}")
    print(f"ratio scipy / vmapped = {t_scipy / t_batch:.2f}")
    print(f"ratio scipy / loop    = {t_scipy / t_loop:.2f}")
    print(f"agreement: vmapped vs loop max rel. diff {diff_loop:.1e}; scipy vs LM max "
          f"|diff| {diff_sp:.2f} standard errors")


if __name__ == "__main__":
    main()
