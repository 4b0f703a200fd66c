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
(benchmarks/RESULTS.md, "Session 3".)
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
            return diffrax.diffeqsolve(diffrax.ODETerm(f), solver, 0.0, 10.0, 1e-3, y0,
                                       stepsize_controller=ctrl, max_steps=200_000,
                                       saveat=diffrax.SaveAt(t1=True),
                                       adjoint=diffrax.ForwardMode())
        return run

    y0 = jnp.ones(6)
    pid = diffrax.PIDController(rtol=1e-8, atol=1e-8, icoeff=1.0, pcoeff=0.0)
    rows = [("constant step", diffrax.ConstantStepSize()), ("PID", pid)]
    for n in (21, 201, 2001):
        ts = jnp.linspace(0.0, 10.0, n)
        rows.append((f"PID + diffrax clip, {n} corners",
                     diffrax.ClipStepSizeController(pid, jump_ts=ts)))
        rows.append((f"PID + CornerClipController, {n} corners",
                     CornerClipController(pid, jump_ts=ts)))
    print("## trivial right-hand side: us per step")
    for name, ctrl in rows:
        cells = []
        for sname, solver in (("diffrax.Tsit5", diffrax.Tsit5()),
                              ("UnrolledTsit5", I.UnrolledTsit5())):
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
                pid = diffrax.PIDController(rtol=self.rtol, atol=self.atol,
                                            pcoeff=self.pcoeff, icoeff=self.icoeff)
                return make_ctrl(pid, waveform, cycles)
        return C(solver=I.UnrolledTsit5(), rtol=1e-7, atol=1e-7, pcoeff=0.4, icoeff=0.3)

    cfgs = {
        "diffrax clip": ctrl_cfg(lambda p, w, c: diffrax.ClipStepSizeController(
            p, jump_ts=w.corners(c))),
        "CornerClipController": ctrl_cfg(lambda p, w, c: CornerClipController(
            p, jump_ts=w.corners(c))),
        "PeriodicCornerClip (default)": I.SolverConfig(solver=I.UnrolledTsit5(), rtol=1e-7,
                                                       atol=1e-7, pcoeff=0.4, icoeff=0.3),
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
        same = steps["diffrax clip"] == steps["PeriodicCornerClip (default)"] and \
            x1["diffrax clip"] == x1["PeriodicCornerClip (default)"]
        print(f"{c} cycles: " + "  ".join(f"{k} {best[k] / steps[k] * 1e6:.2f}" for k in cfgs)
              + f"  (default takes diffrax's steps exactly: {same})", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, nargs="+", default=[10, 100, 1000])
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args(argv)
    print(f"# profile_loop on {machine()}\n")
    trivial(a.repeats)
    idm(a.cycles, a.repeats)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
