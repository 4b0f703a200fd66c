"""Benchmark: N batched fits, and one 5-parameter LM fit on 3000 samples, vs scipy.

    python benchmarks/bench_fit.py [--n 64] [--devices 2] [--no-loop] [--no-single]

**Batch.** The fixed-body rig (eq. 6), 2 ellipse cycles at 20 kHz (121 samples), 5 nm
sensor noise plus the 10 nm quantum, alpha, beta, gamma free (a different noise draw
per recording). Ways to fit the same N recordings from the same start:

1. ``idm_jax.fit_batch`` on one device: one jitted, vmapped Levenberg-Marquardt call
   (optimistix), forward-mode Jacobians through the ODE solve; and the same with
   ``solver=optimistix.Dogleg(rtol=1e-8, atol=1e-4)``, and with the ODE solves'
   stages unrolled (``config=SolverConfig(solver=UnrolledTsit5(), rtol=1e-8, atol=1e-8,
   pcoeff=0, icoeff=1, adjoint=ForwardMode())``);
2. with ``--devices D`` (D > 1): the same call sharded over D host CPU devices
   (``XLA_FLAGS=--xla_force_host_platform_device_count=D``, set by this script before
   JAX starts; the batch mesh of :func:`idm_jax.batch_mesh`), so that the D cores
   each fit N/D recordings;
3. a Python loop of ``idm_jax.fit`` (the same compiled LM, one recording at a time);
4. ``scipy.optimize.least_squares`` (method 'lm'), finite-difference Jacobians, the
   residual being the same jitted simulation (``idm_jax.fit.residual_function``): the
   peer that isolates what batching and forward-mode Jacobians buy;
5. the lab's own fit (``--lab N``, default 16 of the recordings, timed per fit): the same
   ``least_squares`` around scipy ``solve_ivp`` (LSODA, rtol 1e-8) with a Python
   right-hand side (``_common.rig_x_python``), what a lab writes without idm_jax
   (finite-difference step 1e-4, above the solver's noise).

**Single fit.** A stepping recording, 10 ellipse cycles at 100 kHz (3001 samples),
alpha, beta, gamma, mu_s, sigma0 free from a start 10-20 % off: ``idm_jax.fit``
against scipy ``least_squares`` on the same jitted residual.

Compile times are reported apart (each path is warmed up first). Every ratio comes
from one run of this script.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

FREE = ("alpha", "beta", "gamma")
FREE5 = ("alpha", "beta", "gamma", "mu_s", "sigma0")


def _args(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=64, help="number of batched fits (default 64)")
    ap.add_argument(
        "--devices",
        type=int,
        default=1,
        help="host CPU devices to shard fit_batch over (default 1)",
    )
    ap.add_argument("--no-loop", action="store_true", help="skip the Python loop of fit")
    ap.add_argument("--no-single", action="store_true", help="skip the 5-parameter fit")
    ap.add_argument(
        "--lab",
        type=int,
        default=16,
        help="recordings fitted by the lab peer (scipy + solve_ivp, Python "
        "right-hand side; 0 skips it; its time per fit is scaled to --n)",
    )
    return ap.parse_args(argv)


def main(argv=None):
    args = _args(argv)
    if args.devices > 1:  # must happen before JAX initialises its backend
        flag = f"--xla_force_host_platform_device_count={args.devices}"
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + flag).strip()
    import equinox as eqx
    import jax
    from _common import machine, save_json  # noqa: E402  (imports jax: after XLA_FLAGS)
    from scipy.optimize import least_squares

    import idm_jax as I
    from idm_jax import synth
    from idm_jax.fit import fit, fit_batch, residual_function

    TRUE = I.IDMParams(alpha=0.5, beta=0.01, gamma=0.002)
    START = I.IDMParams(alpha=0.4, beta=0.012, gamma=0.001)

    def recordings(n):
        return [
            synth.measure(
                I.FixedBody(TRUE),
                I.waveforms.ellipse(),
                2,
                fs=20e3,
                noise=5e-9,
                experiment="fixed_body",
                seed=s,
                name=f"r{s}.csv",
            )
            for s in range(n)
        ]

    def scipy_setup(model, rec, free, config=None):
        fn, y0, info = residual_function(model, [rec], free, config=config)
        base = info.args

        @jax.jit
        def fn_jit(y, x):
            return fn(y, eqx.tree_at(lambda p: p.xs, base, (x,)))

        return fn_jit, y0, info

    def scipy_fit(x, fn_jit, y0, diff_step=None):
        sol = least_squares(
            lambda y: np.asarray(fn_jit(y, x)),
            np.asarray(y0),
            method="lm",
            x_scale=1.0,
            xtol=1e-10,
            ftol=1e-10,
            diff_step=diff_step,
        )
        return sol.x, sol.nfev

    def timed(fn):
        t0 = time.perf_counter()
        out = fn()
        return time.perf_counter() - t0, out

    print(
        f"machine: {machine()}; {jax.device_count()} JAX device(s); "
        f"load average at start {os.getloadavg()[0]:.1f}"
    )
    res = {
        "n": args.n,
        "devices": jax.device_count(),
        "machine": machine(),
        "load_start": os.getloadavg()[0],
    }
    recs = recordings(args.n)
    model = I.FixedBody(START)
    import optimistix as optx

    one_dev = I.batch_mesh(jax.devices()[:1])
    # optimistix' Dogleg with a 0.1 nm residual tolerance: the same optima in 5-7 steps
    # where LM (the default) takes 10-45 (RESULTS.md, "Fits")
    dogleg = optx.Dogleg(rtol=1e-8, atol=1e-4)
    import diffrax

    # and the ODE solves with their stages unrolled: lanes pay in a batch
    unrolled = dataclasses.replace(
        I.TSIT5_SOLVER, solver=I.UnrolledTsit5(), adjoint=diffrax.ForwardMode()
    )
    batches = [
        ("fit_batch, 1 device", one_dev, None, None),
        ("fit_batch, 1 device, Dogleg", one_dev, dogleg, None),
        ("fit_batch, 1 device, Dogleg, UnrolledTsit5", one_dev, dogleg, unrolled),
    ]
    if jax.device_count() > 1:
        batches.append((f"fit_batch, sharded over {jax.device_count()} devices", None, None, None))
    print(f"\n== {args.n} fixed-body recordings, 121 samples each, free {FREE}")

    c_single, _ = timed(lambda: fit(model, recs[:1], FREE))
    out_b = {}
    for label, mesh, solver, cfg in batches:
        first, _ = timed(
            lambda: fit_batch(
                model, [[r] for r in recs], FREE, mesh=mesh, solver=solver, config=cfg
            )
        )
        t, b = timed(
            lambda: fit_batch(
                model, [[r] for r in recs], FREE, mesh=mesh, solver=solver, config=cfg
            )
        )
        out_b[label] = (first - t, t, b)
        print(
            f"{label:42s}: {t:8.2f} s  ({t / args.n * 1e3:.0f} ms per fit, at most "
            f"{max(x.n_iter for x in b)} steps; compile {first - t:.1f} s)",
            flush=True,
        )
    t_loop = None
    if not args.no_loop:
        t_loop, loop = timed(lambda: [fit(model, [r], FREE) for r in recs])
        print(
            f"{'python loop of fit':42s}: {t_loop:8.2f} s  ({t_loop / args.n * 1e3:.0f} ms "
            f"per fit)",
            flush=True,
        )
    fn_jit, y0, info = scipy_setup(model, recs[0], FREE)
    y0 = info.to_y({n: float(getattr(START, n)) for n in FREE})
    c_scipy, _ = timed(lambda: fn_jit(y0, recs[0].x).block_until_ready())
    t_scipy, sp = timed(lambda: [scipy_fit(np.asarray(r.x), fn_jit, y0) for r in recs])
    print(
        f"{'scipy least_squares (FD Jacobian)':42s}: {t_scipy:8.2f} s  "
        f"({t_scipy / args.n * 1e3:.0f} ms per fit, "
        f"{np.mean([s[1] for s in sp]):.0f} residual evaluations per fit)"
    )
    # scipy on the residual with unrolled stages too (the fair peer of that row)
    fn_u, _, _ = scipy_setup(model, recs[0], FREE, unrolled)
    fn_u(y0, recs[0].x).block_until_ready()
    t_scipy_u, spu = timed(lambda: [scipy_fit(np.asarray(r.x), fn_u, y0) for r in recs])
    print(
        f"{'scipy least_squares, UnrolledTsit5 residual':42s}: {t_scipy_u:8.2f} s  "
        f"({t_scipy_u / args.n * 1e3:.0f} ms per fit)"
    )
    t_u = out_b["fit_batch, 1 device, Dogleg, UnrolledTsit5"][1]
    print(
        f"ratio scipy (UnrolledTsit5 residual) / fit_batch, Dogleg, UnrolledTsit5 = "
        f"{t_scipy_u / t_u:6.2f}"
    )
    res["scipy_unrolled_s"] = t_scipy_u
    print(f"compile: fit {c_single:.1f} s, scipy residual {c_scipy:.1f} s")
    ref = out_b["fit_batch, 1 device"][2]
    for label, (comp, t, b) in out_b.items():
        diff = max(
            abs(x.values[n] - y.values[n]) / abs(y.values[n]) for x, y in zip(b, ref) for n in FREE
        )
        sp_diff = max(
            abs(info.to_values(s[0])[n] - x.values[n]) / x.stderr[n]
            for s, x in zip(sp, b)
            for n in FREE
        )
        print(
            f"ratio scipy / {label:30s} = {t_scipy / t:6.2f}  (vs 1-device batch: max rel. "
            f"diff {diff:.1e}; vs scipy: max {sp_diff:.2f} standard errors)"
        )
        res[label] = {"time_s": t, "compile_s": comp, "scipy_ratio": t_scipy / t}
    if args.lab:
        from _common import rig_x_python

        ts0 = np.asarray(recs[0].t - recs[0].t[0])
        clean = rig_x_python(TRUE.to_floats(), ts0)
        ref_clean = np.asarray(I.simulate_fixed_body(TRUE, I.waveforms.ellipse(), 2, ts=ts0).x)
        agree = float(np.max(np.abs(clean - ref_clean)))

        def lab_fit(rec):
            t = np.asarray(rec.t - rec.t[0])
            x = np.asarray(rec.x)
            base = START.to_floats()

            def fn(y):
                q = dict(base, **{n: float(v) for n, v in zip(FREE, y)})
                return (rig_x_python(q, t) - x) * 1e6  # um, as idm_jax's residual

            y0 = np.array([base[n] for n in FREE])
            # a finite-difference step above the ODE solver's noise (rtol 1e-8): with
            # scipy's default (sqrt(eps)) the fits stopped 179 standard errors away
            sol = least_squares(
                fn, y0, method="lm", x_scale="jac", xtol=1e-10, ftol=1e-10, diff_step=1e-4
            )
            return sol.x, sol.nfev

        nl = min(args.lab, args.n)
        t_lab, lab = timed(lambda: [lab_fit(r) for r in recs[:nl]])
        per = t_lab / nl
        lab_diff = max(
            abs(v[0][i] - x.values[n]) / x.stderr[n]
            for v, x in zip(lab, ref)
            for i, n in enumerate(FREE)
        )
        t1 = out_b["fit_batch, 1 device"][1]
        print(
            f"{'lab: scipy least_squares + solve_ivp':42s}: {per * args.n:8.2f} s for "
            f"{args.n} ({per * 1e3:.0f} ms per fit, {nl} fitted, "
            f"{np.mean([v[1] for v in lab]):.0f} solves per fit); its model agrees with "
            f"idm_jax to {agree * 1e9:.2f} nm; optima within {lab_diff:.2f} standard errors"
        )
        print(f"ratio lab / fit_batch 1 device = {per * args.n / t1:6.2f}  (target >= 10x)")
        t1d = out_b["fit_batch, 1 device, Dogleg"][1]
        print(f"ratio lab / fit_batch 1 device, Dogleg = {per * args.n / t1d:6.2f}")
        print(f"ratio lab / fit_batch 1 device, Dogleg, UnrolledTsit5 = {per * args.n / t_u:6.2f}")
        res["lab_ratio_vs_batch_dogleg_unrolled"] = per * args.n / t_u
        res["lab"] = {
            "per_fit_s": per,
            "fitted": nl,
            "nfev": float(np.mean([v[1] for v in lab])),
            "agree_m": agree,
            "ratio_vs_batch": per * args.n / t1,
            "ratio_vs_batch_dogleg": per * args.n / t1d,
            "max_diff_se": lab_diff,
        }
    if t_loop is not None:
        print(f"ratio loop / fit_batch 1 device = {t_loop / out_b['fit_batch, 1 device'][1]:.2f}")
        print(f"ratio scipy / loop             = {t_scipy / t_loop:.2f}")
    res.update(scipy_s=t_scipy, loop_s=t_loop, compile_fit_s=c_single)

    if not args.no_single:
        true5 = TRUE
        rec = synth.measure(
            I.IDM(true5),
            I.waveforms.ellipse(),
            10,
            fs=100e3,
            noise=5e-9,
            seed=1,
            name="stepping.csv",
        )
        start5 = true5.replace(
            alpha=0.45,
            beta=0.011,
            gamma=0.0018,
            mu_s=float(true5.mu_s) * 1.1,
            sigma0=float(true5.sigma0) * 0.8,
        )
        m5 = I.IDM(start5)
        print(
            f"\n== one stepping recording, 10 ellipse cycles at 100 kHz ({len(rec)} samples), "
            f"free {FREE5}"
        )
        # rtol 1e-4 (fit's default is 1e-8): the forward sensitivities are accurate to
        # ~1e-3 at the default solver tolerance, and with rtol 1e-6 or 1e-8 LM reaches
        # the optimum in ~12 steps (the rms residual no longer changes in 4 digits) but
        # cannot certify it and runs on to max_steps = 50 (see RESULTS.md)
        first, _ = timed(lambda: fit(m5, [rec], FREE5, rtol=1e-4))
        t_lm, r5 = timed(lambda: fit(m5, [rec], FREE5, rtol=1e-4))
        timed(lambda: fit(m5, [rec], FREE5, solver=dogleg))
        t_dl, r5d = timed(lambda: fit(m5, [rec], FREE5, solver=dogleg))
        d_dl = max(abs(r5d.values[n] - r5.values[n]) / r5.stderr[n] for n in FREE5)
        fn5, y5, info5 = scipy_setup(m5, rec, FREE5)
        c5, _ = timed(lambda: fn5(y5, rec.x).block_until_ready())
        t_sp5, (ys, nfev) = timed(lambda: scipy_fit(np.asarray(rec.x), fn5, y5))
        vs = info5.to_values(ys)
        d5 = max(abs(vs[n] - r5.values[n]) / r5.stderr[n] for n in FREE5)
        err = max(abs(r5.values[n] - float(getattr(true5, n))) / r5.stderr[n] for n in FREE5)
        err_sp = max(abs(vs[n] - float(getattr(true5, n))) / r5.stderr[n] for n in FREE5)
        rms = lambda y: float(np.sqrt(np.mean(np.asarray(fn5(y, rec.x)) ** 2))) * 1e-6
        # scipy again with a finite-difference step above the ODE solver's noise
        t_sp5b, (ysb, nfevb) = timed(lambda: scipy_fit(np.asarray(rec.x), fn5, y5, diff_step=1e-4))
        vsb = info5.to_values(ysb)
        err_spb = max(abs(vsb[n] - float(getattr(true5, n))) / r5.stderr[n] for n in FREE5)
        print(
            f"{'idm_jax fit (LM, forward-mode Jacobian)':42s}: {t_lm:8.2f} s  "
            f"({r5.n_iter} steps, converged {r5.success}, {t_lm / max(r5.n_iter, 1):.2f} s "
            f"per step; compile {first - t_lm:.1f} s); target <= 10 s; rms "
            f"{r5.rmse_total:.4e} m, {err:.1f} standard errors from the truth"
        )
        print(
            f"{'idm_jax fit, Dogleg (atol 1e-4)':42s}: {t_dl:8.2f} s  ({r5d.n_iter} steps, "
            f"converged {r5d.success}); {d_dl:.3f} standard errors from the LM optimum"
        )
        print(
            f"{'scipy least_squares (FD Jacobian)':42s}: {t_sp5:8.2f} s  ({nfev} residual "
            f"evaluations; residual compile {c5:.1f} s); rms {rms(ys):.4e} m, "
            f"{err_sp:.1f} standard errors from the truth"
        )
        print(
            f"{'scipy least_squares, diff_step 1e-4':42s}: {t_sp5b:8.2f} s  ({nfevb} residual "
            f"evaluations); rms {rms(ysb):.4e} m, {err_spb:.1f} standard errors from the truth"
        )
        print(
            f"ratio scipy / idm_jax fit = {t_sp5 / t_lm:.2f} (diff_step 1e-4: "
            f"{t_sp5b / t_lm:.2f}); scipy vs fit max {d5:.2f} standard errors"
        )
        res["single_dogleg"] = {"time_s": t_dl, "n_iter": r5d.n_iter, "diff_se": d_dl}
        res["single"] = {
            "time_s": t_lm,
            "n_iter": r5.n_iter,
            "success": r5.success,
            "compile_s": first - t_lm,
            "scipy_s": t_sp5,
            "scipy_nfev": int(nfev),
            "n_samples": len(rec),
            "max_err_se": err,
            "scipy_err_se": err_sp,
            "scipy_ds_s": t_sp5b,
            "scipy_ds_nfev": int(nfevb),
            "scipy_ds_err_se": err_spb,
        }
    res["load_end"] = os.getloadavg()[0]
    print(f"\nload average at end {res['load_end']:.1f}")
    print(f"wrote {save_json('bench_fit', res)}")


if __name__ == "__main__":
    main()
