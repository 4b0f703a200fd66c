"""Profile: what diffrax's step loop costs per step, and what the corner clipping costs.

    python benchmarks/profile_loop.py [--cycles 10 100 1000] [--repeats 5]

1. A trivial right-hand side (y' = -1000 y, 6 states, rtol = atol = 1e-8, I control):
   us per step of diffrax.Tsit5 and idm_jax.UnrolledTsit5 with a constant step, a PID
   controller, and PID + corner clipping (diffrax.ClipStepSizeController and
   idm_jax._clip.CornerClipController) at 21, 201 and 2001 corners.
2. The IDM (forward ellipse, alpha = 0, UnrolledTsit5, rtol = atol = 1e-7, PI 0.4/0.3)
   at each cycle count: diffrax's clip, the table clip (CornerClipController), the default
   (PeriodicCornerClip) and no clipping at all (wrong near the corners: a bound),
   interleaved, min of the repeats. Same steps are checked, not assumed.
3. ``--solvers``: the IDM with diffrax.Tsit5 against UnrolledTsit5 (10 cycles,
   TSIT5_SOLVER's tolerances; one lane and a 64-lane batch), and the first-call
   (compile) time of a 5-parameter ``fit`` with each solver.
(benchmarks/RESULTS.md, "The step loop and the corner clip".)
"""

from __future__ import annotations

import argparse
import time

from _common import I, machine


def _best(fn, repeats):
    import jax

    out = fn()
    jax.block_until_ready(out)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        jax.block_until_ready(out)
        best = min(best, time.perf_counter() - t0)
    return best, out


def trivial(repeats):
    import diffrax
    import jax
    import jax.numpy as jnp

    from idm_jax._clip import CornerClipController

    def f(t, y, args):
        return -1e3 * y

    def make(solver, ctrl):
        @jax.jit
        def run(y0):
            return diffrax.diffeqsolve(
                diffrax.ODETerm(f),
                solver,
                0.0,
                10.0,
                1e-3,
                y0,
                stepsize_controller=ctrl,
                max_steps=200_000,
                saveat=diffrax.SaveAt(t1=True),
                adjoint=diffrax.ForwardMode(),
            )

        return run

    y0 = jnp.ones(6)
    pid = diffrax.PIDController(rtol=1e-8, atol=1e-8, icoeff=1.0, pcoeff=0.0)
    rows = [("constant step", diffrax.ConstantStepSize()), ("PID", pid)]
    for n in (21, 201, 2001):
        ts = jnp.linspace(0.0, 10.0, n)
        rows.append(
            (f"PID + diffrax clip, {n} corners", diffrax.ClipStepSizeController(pid, jump_ts=ts))
        )
        rows.append(
            (f"PID + CornerClipController, {n} corners", CornerClipController(pid, jump_ts=ts))
        )
    print("## trivial right-hand side: us per step")
    for name, ctrl in rows:
        cells = []
        for sname, solver in (
            ("diffrax.Tsit5", diffrax.Tsit5()),
            ("UnrolledTsit5", I.UnrolledTsit5()),
        ):
            if "CornerClip" in name and sname == "diffrax.Tsit5":
                continue
            run = make(solver, ctrl)
            t, sol = _best(lambda: run(y0), repeats)
            cells.append(f"{sname} {t / int(sol.stats['num_steps']) * 1e6:.2f}")
        print(f"{name:45s} " + "  ".join(cells), flush=True)


def idm(cycles, repeats):
    import diffrax

    from idm_jax._clip import CornerClipController

    def ctrl_cfg(make_ctrl):
        class C(I.SolverConfig):
            def controller(self, waveform, cycles):
                pid = diffrax.PIDController(
                    rtol=self.rtol, atol=self.atol, pcoeff=self.pcoeff, icoeff=self.icoeff
                )
                return make_ctrl(pid, waveform, cycles)

        return C(solver=I.UnrolledTsit5(), rtol=1e-7, atol=1e-7, pcoeff=0.4, icoeff=0.3)

    cfgs = {
        "diffrax clip": ctrl_cfg(
            lambda p, w, c: diffrax.ClipStepSizeController(p, jump_ts=w.corners(c))
        ),
        "CornerClipController": ctrl_cfg(
            lambda p, w, c: CornerClipController(p, jump_ts=w.corners(c))
        ),
        "PeriodicCornerClip (default)": I.SolverConfig(
            solver=I.UnrolledTsit5(), rtol=1e-7, atol=1e-7, pcoeff=0.4, icoeff=0.3
        ),
        "no clip (a bound)": ctrl_cfg(lambda p, w, c: p),
    }
    m, w = I.IDM(I.IDMParams(alpha=0.0)), I.waveforms.ellipse("forward", 100.0)
    print("\n## IDM, forward ellipse: us per step (interleaved, min of repeats)")
    for c in cycles:
        best = {k: float("inf") for k in cfgs}
        steps, x1 = {}, {}
        for k, cfg in cfgs.items():
            tr = I.simulate_final(m, w, c, config=cfg)
            steps[k], x1[k] = int(tr.num_steps), float(tr.x1[-1])
        for _ in range(repeats if c <= 100 else max(1, repeats // 2)):
            for k, cfg in cfgs.items():
                t, _ = _best(lambda: I.simulate_final(m, w, c, config=cfg).x1, 1)
                best[k] = min(best[k], t)
        same = (
            steps["diffrax clip"] == steps["PeriodicCornerClip (default)"]
            and x1["diffrax clip"] == x1["PeriodicCornerClip (default)"]
        )
        print(
            f"{c} cycles: "
            + "  ".join(f"{k} {best[k] / steps[k] * 1e6:.2f}" for k in cfgs)
            + f"  (default takes diffrax's steps exactly: {same})",
            flush=True,
        )


def solvers(repeats):
    import dataclasses

    import diffrax
    import numpy as np

    from idm_jax import synth
    from idm_jax.fit import FIT_SOLVER, fit

    m, w = I.IDM(I.IDMParams(alpha=0.1)), I.waveforms.ellipse("forward", 100.0)
    cfgs = {
        "diffrax.Tsit5": I.TSIT5_SOLVER,
        "UnrolledTsit5": dataclasses.replace(I.TSIT5_SOLVER, solver=I.UnrolledTsit5()),
    }
    ps = I.stack([I.IDM(I.IDMParams(alpha=0.0, sigma0=s)) for s in np.linspace(8e5, 1.2e6, 64)])
    ws = I.stack([w] * 64)
    print("\n## solvers on the IDM (10 cycles / 2 cycles x 64 lanes; us per (lane-)step)")
    for k, cfg in cfgs.items():
        t1, tr = _best(lambda: I.simulate_final(m, w, 10, config=cfg), repeats)
        tb, trb = _best(lambda: I.simulate_batch(ps, ws, 2, config=cfg), max(1, repeats // 2))
        n1, nb = int(tr.num_steps), int(np.max(np.asarray(trb.num_steps)))
        print(
            f"{k:15s} one lane {t1 / n1 * 1e6:.2f}  64 lanes {tb / nb / 64 * 1e6:.3f}", flush=True
        )
    rec = synth.measure(m, w, 2, fs=25e3, noise=3e-9, seed=0, name="r.csv")
    free = ("alpha", "beta", "gamma", "mu_s", "sigma0")
    for k, solver in (("diffrax.Tsit5", diffrax.Tsit5()), ("UnrolledTsit5", I.UnrolledTsit5())):
        cfg = __import__("equinox").tree_at(lambda c: c.solver, FIT_SOLVER, solver)
        t0 = time.perf_counter()
        fit(I.IDM(I.IDMParams(alpha=0.25)), [rec], free, max_steps=5, throw=False, config=cfg)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        fit(I.IDM(I.IDMParams(alpha=0.26)), [rec], free, max_steps=5, throw=False, config=cfg)
        print(
            f"fit, 5 parameters, {k}: first call {first:.1f} s, second "
            f"{time.perf_counter() - t0:.2f} s",
            flush=True,
        )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, nargs="+", default=[10, 100, 1000])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument(
        "--solvers",
        action="store_true",
        help="only the diffrax.Tsit5 / UnrolledTsit5 comparison (part 3)",
    )
    a = ap.parse_args(argv)
    print(f"# profile_loop on {machine()}\n")
    if a.solvers:
        solvers(a.repeats)
        return 0
    trivial(a.repeats)
    idm(a.cycles, a.repeats)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
