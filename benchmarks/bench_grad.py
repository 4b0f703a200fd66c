"""Gradient cost: d(final x1)/d(parameters) for 1, 5 and 20 parameters, with forward
mode and with the reverse-mode adjoints diffrax offers, as a ratio to one forward solve
(issue 7 item 1). Forward ellipse, no hysteresis, TSIT5_SOLVER (diffrax's Tsit5 at 1e-8).

Modes:
- `jax.grad`, automatic (the project default, SolverConfig(adjoint=None)): reverse mode
  assembled from forward-mode sensitivities (one vmapped jvp per parameter);
- `jax.jacfwd` with diffrax.ForwardMode;
- `jax.grad` with diffrax.RecursiveCheckpointAdjoint, DirectAdjoint, BacksolveAdjoint.
Also the largest relative difference from the forward-mode gradient (which converges
with the tolerance; see SolverConfig's note on diffrax's reverse-mode adjoints here).

    python benchmarks/bench_grad.py [--cycles 2] [--counts 1 5 20] [--no-backsolve]
        [--default-config]
"""

from __future__ import annotations

import argparse
import dataclasses

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
from _common import I, W, machine, save_json, table, timeit

ORDER = [
    "sigma0",
    "alpha",
    "c_p",
    "mu_k",
    "sigma1",
    "mu_s",
    "k_p",
    "m1",
    "m2",
    "d33",
    "sigma2",
    "v_s",
    "N",
    "beta",
    "gamma",
    "n",
    "A_p",
    "E_p",
    "l",
    "m_p",
]


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--cycles", type=int, default=2)
    ap.add_argument("--counts", type=int, nargs="+", default=[1, 5, 20])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--no-backsolve", action="store_true")
    ap.add_argument(
        "--default-config",
        action="store_true",
        help="SolverConfig() (UnrolledDopri8, 1e-6, PI) instead of TSIT5_SOLVER",
    )
    a = ap.parse_args(argv)
    # TSIT5_SOLVER (diffrax's Tsit5, 1e-8, integral control), or SolverConfig()
    solver_base = I.SolverConfig() if a.default_config else I.TSIT5_SOLVER

    def _cfg(adjoint=None):
        return dataclasses.replace(solver_base, adjoint=adjoint)

    base = I.IDMParams(alpha=0.1)  # small, non-zero hysteresis: every parameter matters
    w = W.ellipse()
    cyc = a.cycles
    print(f"# bench_grad on {machine()}")
    print(f"d x1({cyc} cycles) / d theta, forward ellipse, alpha = 0.1; min of {a.repeats} runs\n")

    def x1_of(theta, names, cfg):
        p = base.replace(**dict(zip(names, theta)))
        return I.simulate_final(p, w, cyc, config=cfg).x1[-1]

    _, t_fwd, _ = timeit(lambda: I.simulate_final(base, w, cyc, config=_cfg()).x1, a.repeats)
    print(f"one forward solve: {t_fwd:.4f} s\n")
    modes = [
        ("jax.grad, automatic (the package's rule)", "rev", _cfg()),
        ("jax.jacfwd, ForwardMode", "fwd", _cfg(adjoint=diffrax.ForwardMode())),
        (
            "jax.grad, RecursiveCheckpointAdjoint",
            "rev",
            _cfg(adjoint=diffrax.RecursiveCheckpointAdjoint()),
        ),
        ("jax.grad, DirectAdjoint", "rev", _cfg(adjoint=diffrax.DirectAdjoint())),
    ]
    if not a.no_backsolve:
        modes.append(
            (
                "jax.grad, BacksolveAdjoint",
                "rev",
                _cfg(adjoint=diffrax.BacksolveAdjoint()),
            )
        )
    rows, res = [], {"forward_solve_s": t_fwd}
    for k in a.counts:
        names = ORDER[:k]
        theta = jnp.array([float(getattr(base, n)) for n in names])
        g_ref = None
        for label, kind, cfg in modes:
            f = lambda th, names=names, cfg=cfg: x1_of(th, names, cfg)
            g = jax.jit(jax.jacfwd(f) if kind == "fwd" else jax.grad(f))
            try:
                first, best, gv = timeit(lambda: g(theta), a.repeats)
            except Exception as exc:  # an adjoint that cannot handle this solve
                rows.append([k, label, "failed", "", "", type(exc).__name__])
                continue
            gv = np.asarray(gv) * np.asarray(theta)  # sensitivities d x1 / d log theta
            if kind == "fwd":
                g_ref = gv
            res[f"{k}:{label}"] = dict(
                s=best, compile_s=first - best, ratio=best / t_fwd, grad=gv.tolist()
            )
            rows.append(
                [k, label, f"{best:.3f}", f"{best / t_fwd:.1f}x", f"{first - best:.1f}", ""]
            )
            print(f"  {k} params, {label}: {best:.3f} s", flush=True)
        # agreement with forward mode
        for r in rows:
            if r[0] == k and r[2] != "failed" and g_ref is not None:
                gv = np.asarray(res[f"{k}:{r[1]}"]["grad"])
                scale = np.max(np.abs(g_ref))
                r[5] = f"{np.max(np.abs(gv - g_ref)) / scale:.1e}"
    print()
    print(
        table(
            rows,
            [
                "params",
                "mode",
                "time [s]",
                "/ forward solve (target <= 5x at 5)",
                "compile [s]",
                "max |g - g_fwd| / max|g_fwd|",
            ],
        )
    )
    print(f"\nwrote {save_json('bench_grad', {'grad': res, 'cycles': cyc})}")


if __name__ == "__main__":
    main()
