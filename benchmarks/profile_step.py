"""Profile: where the ~4 us of one Tsit5 step go, by swapping parts of the drive.

    python benchmarks/profile_step.py [--repeats 7] [--batch 64]
    python benchmarks/profile_step.py --check     # the new drive against the old one

Times `simulate_final` (10 ellipse cycles, alpha = 0.1, TSIT5_SOLVER) in ONE process
for variants of the superellipse drive's fall (``waveforms._fall_with_rates``), each
compiled separately and timed interleaved (minimum over repeats), and counts the XLA
kernels ("thunks") the compiled step loop runs per step:

- ``old (17 fn)``: the fall as it was before the lean rewrite (kept here, only for this
  comparison): both the p >= 1 and the p < 1 branch and both halves of a two-branch
  ``where`` evaluated, 17 exp/log/log1p/expm1 per evaluation;
- ``new (8 fn)``: the package's fall: one chain for both branches (a ``where`` selects
  the arguments), every power an exp of a shared log, 8 transcendental functions, and
  its four results behind one ``optimization_barrier`` (so XLA evaluates it once per
  stage in a kernel of its own);
- ``new, fused``: the same without that barrier: XLA fuses the fall into the vector
  field's kernel (one kernel fewer per stage) and re-evaluates it there, which costs
  little on one lane but most of the gain in a vmapped batch;
- ``old + 1 ulp``: the old fall with F scaled by (1 + 2^-52): how far a 1-ulp change of
  the drive alone moves x1 (the adaptive mesh flips a few accept/reject decisions);
- ``cheap (bound)``: a fall without transcendental functions (WRONG values: only an
  upper bound of what any rewrite of the drive could save).

(An earlier attempt, ``lean``, 10 functions, was inexact at the start of the fall for
p near 1 and gave NaN derivatives at the clamped segment ends; the new fall is exact
there, see ``--check``.)

``--check`` compares the new drive (t, dt/dtau, V, dV/dtau) with the old one on a dense
phase-time grid over two cycles plus the corners and their neighbours (1 ulp to 1e-6),
for p in {1, 1.0001, 1.5, 2, 3, 5} (and 0.9999, 0.7, 0.3), forward and backward: values
and jax.jacfwd derivatives w.r.t. (p, V_max, T, t_r), relative error with a floor of
1e-12 x the largest |value| of that component on the grid (derivatives w.r.t. theta:
1e-6 x; d/dtau: 1e-12 x the larger of that and the value's own); and that every value and
derivative (also w.r.t. tau, and reverse mode) is finite.
"""

from __future__ import annotations

import argparse
import contextlib
import re
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import idm_jax as I  # noqa: E402
import idm_jax._simulate as S  # noqa: E402
from idm_jax import waveforms as W  # noqa: E402
from idm_jax.waveforms import _TINY  # noqa: E402


def _pow(x, e):
    return jnp.maximum(x, _TINY) ** e


def old_fall_with_rates(sigma, p):
    """The fall before the lean rewrite (17 transcendental functions), for comparison."""
    inside = (sigma >= 0.0) & (sigma <= 1.0)
    sigma = jnp.where(sigma < 0.0, 0.0, jnp.where(sigma > 1.0, 1.0, sigma))
    ge1 = p >= 1.0
    pa = jnp.where(ge1, p, 1.0)
    pb = jnp.where(ge1, 0.5, p)
    w = 1.0 - sigma
    lw = jnp.log(jnp.maximum(w, _TINY))
    u = jnp.exp(pa * lw)
    ds_a = pa * jnp.exp((pa - 1.0) * lw)
    s_a = 1.0 - u
    small = u < 0.5
    u_s = jnp.where(small, u, 0.25)
    one_minus_sp = jnp.where(small, -jnp.expm1(pa * jnp.log1p(-u_s)), 1.0 - _pow(s_a, pa))
    big = u > 1e-200
    q = jnp.where(big, one_minus_sp / jnp.where(big, u, 1.0), pa)
    lq = jnp.log(q)
    F_a = w * jnp.exp(lq / pa)
    dF_a = -pa * _pow(s_a, pa - 1.0) * jnp.exp(-(pa - 1.0) / pa * lq)
    e = 1.0 / pb
    ls = jnp.log(jnp.maximum(sigma, _TINY))
    s_b = jnp.exp(e * ls)
    ds_b = e * jnp.exp((e - 1.0) * ls)
    F_b = jnp.exp(e * lw)
    dF_b = -e * jnp.exp((e - 1.0) * lw)
    z = jnp.where(inside, 1.0, 0.0)
    return (
        jnp.where(ge1, s_a, s_b),
        z * jnp.where(ge1, ds_a, ds_b),
        jnp.where(ge1, F_a, F_b),
        z * jnp.where(ge1, dF_a, dF_b),
    )


def cheap_fall(sigma, p):
    sigma = jnp.clip(sigma, 0.0, 1.0)
    w = 1.0 - sigma
    return 1.0 - w * w, 2.0 * w, w * (1.0 + 0.1 * sigma), -1.0 + 0.2 * sigma


def thunks_per_step(compiled_text: str) -> tuple[int, int]:
    """(kernels in the step loop's body, kernels per stage of the inner stage loop)."""
    comps = re.split(r"\n(?=%|ENTRY)", compiled_text)
    by = {}
    for c in comps:
        m = re.match(r"(?:ENTRY )?%([\w.\-]+) ", c)
        if m:
            by[m.group(1)] = c
    count = lambda c: len(re.findall(r" (?:fusion|dot|copy|custom-call)\(", c))  # noqa: E731
    loops = re.findall(r"while\(.*?condition=%([\w.\-]+), body=%([\w.\-]+)", compiled_text)
    outer = max(loops, key=lambda cb: len(by[cb[1]].splitlines()))
    inner = re.findall(r"while\(.*?condition=%([\w.\-]+), body=%([\w.\-]+)", by[outer[1]])
    stage = (count(by[inner[0][1]]) + count(by[inner[0][0]])) if inner else 0
    return count(by[outer[1]]) + count(by[outer[0]]), stage


@contextlib.contextmanager
def _using(fall, drive=None):
    """Trace with another fall (and drive method); restores the package's afterwards."""
    orig = W._fall_with_rates, W.Superellipse.drive
    W._fall_with_rates = fall
    W.Superellipse.drive = drive or orig[1]
    try:
        yield
    finally:
        W._fall_with_rates, W.Superellipse.drive = orig


@contextlib.contextmanager
def _no_barrier(on=True):
    """Trace with jax.lax.optimization_barrier as the identity (the ``fused`` variant)."""
    orig = jax.lax.optimization_barrier
    if on:
        jax.lax.optimization_barrier = lambda x: x
    try:
        yield
    finally:
        jax.lax.optimization_barrier = orig


CHECK_P = (1.0, 1.0001, 1.5, 2.0, 3.0, 5.0)  # the acceptance set
EXTRA_P = (0.9999, 0.7, 0.3)  # p < 1: reported (the new fall is the more accurate one)


def check_grid():
    """Two cycles, dense, plus every corner and its neighbours (1 ulp to 1e-6)."""
    pts = [np.linspace(0.0, 2.0, 20001)]
    for c in (0.0, 1 / 6, 5 / 6, 1.0, 7 / 6, 11 / 6, 2.0):
        pts.append(c + np.array([-1e-6, -1e-9, -1e-12, -1e-15, 0.0, 1e-15, 1e-12, 1e-9, 1e-6]))
        pts.append([np.nextafter(c, -1.0), np.nextafter(c, 3.0)])
    tau = np.unique(np.concatenate(pts))
    return tau[(tau >= 0.0) & (tau < 2.0)]


def check(argv_ps=CHECK_P + EXTRA_P) -> bool:
    """The new drive against the old one (see the module docstring); True if it passes."""

    def drive(direction):
        def f(th, tau):
            w = W.Superellipse(V_max=th[1], T=th[2], t_r=th[3], p=th[0], direction=direction)
            return jnp.stack(w.drive(tau))

        return f

    def lossg(direction):  # reverse mode through everything, for finiteness
        return jax.grad(lambda th, tau: jnp.sum(drive(direction)(th, tau)), argnums=(0, 1))

    tau = check_grid()
    ok = True
    print(f"{tau.size} phase times over 2 cycles (corners and neighbours included)")
    print(
        f"{'direction':9s} {'p':>7s} {'value':>9s} {'d/dtheta':>9s} {'(vs max)':>9s} "
        f"{'d/dtau':>9s}  finite (values, jacfwd theta, jacfwd tau, grad)"
    )
    for direction in ("forward", "backward"):
        f = drive(direction)
        fns = {}
        for name, fall in (("old", old_fall_with_rates), ("new", W._fall_with_rates)):
            with _using(fall):
                val = jax.jit(jax.vmap(f, in_axes=(None, 0)))
                jth = jax.jit(jax.vmap(jax.jacfwd(f), in_axes=(None, 0)))
                jtau = jax.jit(jax.vmap(jax.jacfwd(f, argnums=1), in_axes=(None, 0)))
                gr = jax.jit(jax.vmap(lossg(direction), in_axes=(None, 0)))
                th0 = jnp.array([2.0, 100.0, 3e-3, 5e-4])
                for g in (val, jth, jtau, gr):  # trace now, under this fall
                    jax.block_until_ready(g(th0, tau))
                fns[name] = (val, jth, jtau, gr)
        for p in argv_ps:
            th = jnp.array([p, 100.0, 3e-3, 5e-4])
            errs, fin = [], []
            for i in range(3):
                o, n = (np.asarray(fns[k][i](th, tau)) for k in ("old", "new"))
                scale = np.max(np.abs(o), axis=0, keepdims=True)
                if i == 2:  # d/dtau: also floored by the value's own scale (tau is O(1))
                    scale = np.maximum(scale, vscale)  # noqa: F821  (set at i == 0)
                else:
                    vscale = scale.reshape(-1)[:4] if i == 0 else vscale  # noqa: F821, F841
                floor = 1e-6 if i == 1 else 1e-12
                errs.append(float(np.max(np.abs(n - o) / (np.abs(o) + floor * scale + 1e-300))))
                if i == 1:  # and against the largest |derivative|: round-off level?
                    absd = float(np.max(np.abs(n - o) / (scale + 1e-300)))
                fin.append(bool(np.all(np.isfinite(n))))
            g = fns["new"][3](th, tau)
            fin.append(bool(all(np.all(np.isfinite(np.asarray(x))) for x in g)))
            good = all(fin) and (p not in CHECK_P or (errs[0] <= 1e-12 and errs[1] <= 1e-9))
            ok &= good
            print(
                f"{direction:9s} {p:7g} {errs[0]:9.1e} {errs[1]:9.1e} {absd:9.1e} "
                f"{errs[2]:9.1e}  {fin}{'' if good else '  FAIL'}"
            )
    print(
        "check:",
        "PASS" if ok else "FAIL",
        "(values <= 1e-12, d/dtheta <= 1e-9 for p in",
        CHECK_P,
        "; all finite)",
    )
    print(
        "relative errors; floor: 1e-12 x the component's largest |value| on the grid "
        "(values), 1e-6 x its largest |derivative| (d/dtheta: where a derivative is below "
        "that, both forms carry round-off from s = 1 - (1 - sigma)^p, e.g. dV/dp = 6e-13 at "
        "the start of the p = 5 fall, 5.7e-5 off the exact value in both); '(vs max)': "
        "max |new - old| / largest |derivative|"
    )
    print(
        "d/dtau (second derivatives of t and V, unused by the solver) is reported only: "
        "where it differs most (the segment ends) the new fall is the more accurate one"
    )
    return ok


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument(
        "--batch",
        type=int,
        default=1,
        help="lanes of a vmapped batch (default 1: one unbatched solve)",
    )
    ap.add_argument(
        "--check",
        action="store_true",
        help="compare the new drive with the old one instead of timing",
    )
    args = ap.parse_args(argv)
    if args.check:
        return 0 if check() else 1
    new_fall = W._fall_with_rates

    def old_ulp(sigma, p):
        s, ds, F, dF = old_fall_with_rates(sigma, p)
        return s, ds, F * (1.0 + 2.0**-52), dF

    variants = {
        "old (17 fn)": (old_fall_with_rates, False),
        "new (8 fn)": (new_fall, False),
        "new, fused": (new_fall, True),
        "old + 1 ulp": (old_ulp, False),
        "cheap (bound)": (cheap_fall, False),
    }
    cfg = S.resolve_adjoint(S.TSIT5_SOLVER)
    wave = W.ellipse()
    if args.batch > 1:  # sigma0 spread +-20 %, 2 cycles per lane
        cyc = 2
        model = I.stack(
            [I.IDM(I.IDMParams(alpha=0.1, sigma0=s)) for s in np.linspace(8e5, 1.2e6, args.batch)]
        )
    else:
        model, cyc = I.IDM(I.IDMParams(alpha=0.1)), 10
    ms = S.step_budget(wave, cyc, cfg)

    def make_solve():  # a new function per variant: jax.jit caches traces per function
        def solve(m, w):
            one = lambda mm: S._trajectory(mm, w, cyc, None, cfg, ms, True)  # noqa: E731
            return jax.vmap(one)(m) if args.batch > 1 else one(m)

        return solve

    fns = {}
    for name, (fall, no_barrier) in variants.items():
        with _using(fall), _no_barrier(no_barrier):
            fn = jax.jit(make_solve())
            out = jax.block_until_ready(fn(model, wave))
            fns[name] = (fn, out, thunks_per_step(fn.lower(model, wave).compile().as_text()))
    best = {k: np.inf for k in fns}
    for _ in range(args.repeats):
        for k, (fn, _, _) in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn(model, wave).x1)
            best[k] = min(best[k], time.perf_counter() - t0)
    import os

    lanes = max(args.batch, 1)
    print(
        f"simulate_final, {cyc} ellipse cycles, alpha = 0.1, {lanes} lane(s); load average "
        f"{os.getloadavg()[0]:.1f}"
    )
    base = "old (17 fn)"
    ref = fns[base][1]
    b = best[base] / int(np.max(ref.num_steps)) / lanes
    print(
        f"{'variant':14s} {'steps':>6s} {'ms':>7s} {'us/step/lane':>12s} {'vs old':>8s} "
        f"{'x1 rel. diff':>12s}  kernels/step (loop body + per stage)"
    )
    for k, (fn, out, (outer, stage)) in fns.items():
        n = int(np.max(out.num_steps))
        us = best[k] / n / lanes
        x1, x1r = np.asarray(out.x1)[..., -1], np.asarray(ref.x1)[..., -1]
        rel = float(np.max(np.abs(x1 - x1r) / np.abs(x1r)))
        print(
            f"{k:14s} {n:6d} {best[k] * 1e3:7.1f} {us * 1e6:12.2f} {us / b:8.2f} {rel:12.1e}"
            f"  {outer} + 6 x {stage}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
