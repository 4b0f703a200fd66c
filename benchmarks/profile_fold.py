"""Profile: what folding the exact exponents into the solve saves (idm_jax._fold).

    python benchmarks/profile_fold.py [--cycles 100] [--repeats 5]

1. The vector field alone, in a 20 000-iteration fori_loop (one lane), us per
   evaluation: parameters and waveform as traced arguments (what every solve sees),
   general exponents against folded (n = 1 alone; p = 2 and n = 1), and with every parameter a
   compile-time constant but the general formulas (XLA folds the constants, but does
   not turn exp(2 log x) into x^2).
2. The IDM solve (forward ellipse, alpha = 0, UnrolledTsit5, rtol = atol = 1e-7, PI
   0.4/0.3; and TSIT5_SOLVER), interleaved, min of the repeats: ms per cycle and us
   per step, folded against general.
3. The XLA kernels (fusions, copies, conditionals) in one step of the compiled solve's
   while loop, folded against general: on a CPU each costs ~30 ns to launch.
(benchmarks/RESULTS.md, "Exact exponents compiled into the solve".)
"""

from __future__ import annotations

import argparse
import re
import time
from collections import Counter

from _common import I, machine


def _best(fn, repeats):
    import jax

    jax.block_until_ready(fn())
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return best


def field_costs(repeats):
    import jax

    import idm_jax._fold as F

    p, w = I.IDMParams(alpha=0.0), I.waveforms.ellipse()
    m0 = I.IDM(p)
    scale = m0.state_scale
    N = 20000
    u0 = m0.initial_state() / scale + 0.1

    def make(fold, constant):
        @jax.jit
        def loop(u, args):
            m, wv = (m0, w) if constant else args
            m, wv = F.fold_args(fold, m, wv)

            def body(i, u):
                tau = i * 1e-4
                return u + 1e-6 * (m.rates(tau, u * scale, wv.drive(tau)) / scale)

            return jax.lax.fori_loop(0, N, body, u)

        return lambda: loop(u0, (m0, w))

    rows = []
    for label, fold, const in [
        ("traced, general exponents", (), False),
        ("traced, folded n = 1 only", (("n", 1.0),), False),
        ("traced, folded p = 2, n = 1", (("n", 1.0), ("p", 2.0)), False),
        ("constant parameters, general formulas", (), True),
    ]:
        rows.append((label, _best(make(fold, const), repeats) / N * 1e6))
    return rows


def step_costs(cycles, repeats):
    import idm_jax._fold as F

    p, w = I.IDMParams(alpha=0.0), I.waveforms.ellipse()
    cfgs = [
        (
            "UnrolledTsit5, rtol 1e-7 PI",
            I.SolverConfig(solver=I.UnrolledTsit5(), rtol=1e-7, atol=1e-7, pcoeff=0.4, icoeff=0.3),
        ),
        ("TSIT5_SOLVER", I.TSIT5_SOLVER),
    ]
    rows = []
    for name, cfg in cfgs:
        best = {}
        for _ in range(3):  # interleaved rounds
            for fold in (True, False):
                F.ENABLED = fold
                try:
                    t = _best(lambda: I.simulate_final(p, w, cycles, config=cfg), repeats)
                    steps = int(I.simulate_final(p, w, cycles, config=cfg).num_steps)
                finally:
                    F.ENABLED = True
                best[fold] = min(best.get(fold, (float("inf"), 0)), (t, steps))
        for fold in (True, False):
            t, steps = best[fold]
            rows.append((name, "folded" if fold else "general", t / cycles * 1e3, t / steps * 1e6))
    return rows


def kernels_per_step():
    from idm_jax._fold import with_folds
    from idm_jax._simulate import _simulate_final_jit, resolve_adjoint, step_budget

    p, w = I.IDMParams(alpha=0.0), I.waveforms.ellipse()
    m = I.IDM(p)
    base = I.SolverConfig(solver=I.UnrolledTsit5(), rtol=1e-7, atol=1e-7, pcoeff=0.4, icoeff=0.3)
    out = {}
    for fold in (True, False):
        cfg = resolve_adjoint(with_folds(base, m, w) if fold else base)
        txt = (
            _simulate_final_jit.lower(m, w, 100, None, cfg, step_budget(w, 100, cfg))
            .compile()
            .as_text()
        )
        best = Counter()
        for comp in re.split(r"\n(?=\S.*\{\n)", txt):
            kinds = Counter(re.findall(r"= \S+ (fusion|copy|conditional|while)\(", comp))
            if kinds["fusion"] > best["fusion"]:  # the step loop's body is the largest
                best = kinds
        out["folded" if fold else "general"] = dict(best)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args(argv)
    print(f"# profile_fold on {machine()}\n")
    print("## the vector field alone (us per evaluation)")
    for label, us in field_costs(a.repeats):
        print(f"  {label:38s} {us:.3f}")
    print(f"\n## the solve, {a.cycles} cycles, forward ellipse, alpha = 0 (interleaved, min)")
    for name, kind, ms, us in step_costs(a.cycles, a.repeats):
        print(f"  {name:30s} {kind:8s} {ms:.3f} ms/cycle  {us:.3f} us/step")
    print("\n## XLA kernels in one step of the compiled loop (UnrolledTsit5)")
    for kind, counts in kernels_per_step().items():
        print(f"  {kind:8s} {counts}")


if __name__ == "__main__":
    main()
