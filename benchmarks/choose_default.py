"""Which solver configuration should `SolverConfig()` be? Accuracy on the sixteen
checks of the default, and the cost of a user's first and later `simulate` call.

The checks: x1 after `--cycles` (100) periods within `--target-nm` (1 nm) of a tight
reference (diffrax Dopri8 at rtol = atol = 1e-12) on the ellipse and the triangle,
forward and backward, without hysteresis (alpha = beta = gamma = 0) and with the
default Bouc-Wen values, at 100 V and at 30 V; and the gradient check of
tests/test_model_grad_vmap.py (jax.grad of x1 after 2 cycles with respect to sigma0,
alpha and t_r against central differences of a tight solve, within that test's
tolerances 3e-3, 1e-3, 8e-2). For every candidate: the worst error over the sixteen,
the gradient errors, its steps per cycle on the ellipse, and the time of
``simulate(IDMParams(alpha=0, beta=0, gamma=0), ellipse(), cycles=100)`` (the call a
user writes): its first call (compile and run) and its warm call (the minimum of
`--repeats`). Each candidate runs in its own process, so that one's compiled programs
do not speed up another's first call.

    python benchmarks/choose_default.py [--cycles 100] [--target-nm 1.0] [--repeats 5]
"""

from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import sys

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
from _common import HERE, I, W, machine, save_json, table, timeit

_PI = dict(pcoeff=0.4, icoeff=0.3)
CANDIDATES = {
    "diffrax Tsit5, 1e-8, I": dict(solver="Tsit5", rtol=1e-8),
    "diffrax Tsit5, 1e-7, PI": dict(solver="Tsit5", rtol=1e-7, **_PI),
    "Tsit5 unrolled, 1e-8, I": dict(solver="UnrolledTsit5", rtol=1e-8),
    "Tsit5 unrolled, 1e-7, PI": dict(solver="UnrolledTsit5", rtol=1e-7, **_PI),
    "Dopri5 unrolled, 1e-7, PI": dict(solver="UnrolledDopri5", rtol=1e-7, **_PI),
    "Dopri5 unrolled, 3e-7, PI": dict(solver="UnrolledDopri5", rtol=3e-7, **_PI),
    "Dopri8 unrolled, 1e-6, I": dict(solver="UnrolledDopri8", rtol=1e-6),
    "Dopri8 unrolled, 1e-6, PI": dict(solver="UnrolledDopri8", rtol=1e-6, **_PI),
    "Dopri8 unrolled, 3e-7, I": dict(solver="UnrolledDopri8", rtol=3e-7),
    "Dopri8 unrolled, 3e-7, PI": dict(solver="UnrolledDopri8", rtol=3e-7, **_PI),
    "Dopri8 unrolled, 1e-7, I": dict(solver="UnrolledDopri8", rtol=1e-7),
}
#: the gradient check of tests/test_model_grad_vmap.py: d x1 / d (sigma0, alpha, t_r)
#: after 2 ellipse cycles (scaled Bouc-Wen), relative to central differences of a
#: Dopri8 rtol = atol = 1e-12 solve, and that test's tolerances
GRAD_X0 = np.array([1e6, 0.0625, 5e-4])
GRAD_TOL = np.array([3e-3, 1e-3, 8e-2])


def config(spec: dict) -> I.SolverConfig:
    s = dict(spec)
    name = s.pop("solver")
    solver = getattr(I, name)() if name.startswith("Unrolled") else getattr(diffrax, name)()
    r = s.pop("rtol")
    control = {"pcoeff": 0.0, "icoeff": 1.0, **s}  # integral control unless PI is named
    return I.SolverConfig(solver=solver, rtol=r, atol=r, **control)


def cases():
    """The sixteen checks: (label, params, waveform)."""
    off = I.IDMParams(alpha=0.0, beta=0.0, gamma=0.0)
    on = I.IDMParams()
    for shape, direction, (hname, p), V in itertools.product(
        ("ellipse", "triangle"), ("forward", "backward"), (("off", off), ("on", on)), (100.0, 30.0)
    ):
        w = getattr(W, shape)(direction=direction, V_max=V)
        yield f"{shape} {direction} hysteresis {hname} {V:g} V", p, w


def final_x1(p, w, cycles, cfg) -> float:
    return float(np.asarray(I.simulate_final(p, w, cycles, config=cfg).x1)[-1])


def grad_x1(x, cfg):
    p = I.IDMParams(alpha=x[1], beta=3.75e-4, gamma=-3.75e-4, sigma0=x[0])
    return I.simulate(p, W.ellipse(t_r=x[2]), 2, n_per_cycle=1, config=cfg).x1[-1]


def fd_gradient() -> np.ndarray:
    tight = I.SolverConfig(solver=diffrax.Dopri8(), rtol=1e-12, atol=1e-12, max_steps_per_ms=20000)
    g = []
    for i in range(3):
        dx = np.zeros(3)
        dx[i] = 1e-4 * GRAD_X0[i]
        up, down = (float(grad_x1(jnp.asarray(GRAD_X0 + s * dx), tight)) for s in (1, -1))
        g.append((up - down) / (2 * dx[i]))
    return np.array(g)


def one(name: str, cycles: int, repeats: int, ref: dict) -> dict:
    cfg = config(CANDIDATES[name])
    p0 = I.IDMParams(alpha=0.0, beta=0.0, gamma=0.0)
    w0 = W.ellipse()
    first, warm, tr = timeit(lambda: I.simulate(p0, w0, cycles, config=cfg), repeats)
    _, final, _ = timeit(lambda: I.simulate_final(p0, w0, cycles, config=cfg).x1, repeats)
    errs = {}
    for label, p, w in cases():
        x1 = final_x1(p, w, cycles, cfg)
        errs[label] = abs(x1 - ref[label]) * 1e9
    fd = np.asarray(ref["fd_gradient"])
    g = np.asarray(jax.grad(grad_x1)(jnp.asarray(GRAD_X0), cfg))
    return {
        "gradient_errors": (np.abs(g - fd) / np.abs(fd)).tolist(),
        "first_s": first,
        "warm_s": warm,
        "final_warm_s": final,
        "steps_per_cycle": int(tr.num_steps) / cycles,
        "errors_nm": errs,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cycles", type=int, default=100)
    ap.add_argument("--target-nm", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--only", help=argparse.SUPPRESS)  # one candidate, in a child process
    ap.add_argument("--ref", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.only:
        ref = json.loads(open(a.ref).read())
        print(json.dumps(one(a.only, a.cycles, a.repeats, ref)))
        return 0
    tight = I.SolverConfig(solver=diffrax.Dopri8(), rtol=1e-12, atol=1e-12)
    ref: dict = {label: final_x1(p, w, a.cycles, tight) for label, p, w in cases()}
    ref["fd_gradient"] = fd_gradient().tolist()
    ref_file = HERE / "results" / "choose_default_reference.json"
    ref_file.parent.mkdir(exist_ok=True)
    ref_file.write_text(json.dumps(ref))
    rows, out = [], {}
    for name in CANDIDATES:
        cmd = [sys.executable, __file__, "--only", name, "--ref", str(ref_file)]
        cmd += ["--cycles", str(a.cycles), "--repeats", str(a.repeats)]
        r = subprocess.run(cmd, capture_output=True, text=True, check=True)
        res = json.loads(r.stdout.strip().splitlines()[-1])
        out[name] = res
        worst = max(res["errors_nm"].values())
        gerr = np.asarray(res["gradient_errors"])
        ok = worst <= a.target_nm and bool(np.all(gerr < GRAD_TOL))
        rows.append(
            [
                name,
                f"{worst:.3f}",
                " / ".join(f"{e:.1e}" for e in gerr),
                "yes" if ok else "no",
                f"{res['steps_per_cycle']:.0f}",
                f"{res['first_s']:.2f}",
                f"{res['warm_s'] * 1e3 / a.cycles:.3f}",
                f"{res['final_warm_s'] * 1e3 / a.cycles:.3f}",
            ]
        )
        print(rows[-1], flush=True)
    print(f"\n{machine()}; {a.cycles} cycles, target {a.target_nm} nm\n")
    print(
        table(
            rows,
            [
                "configuration",
                "worst error of 16 [nm]",
                "gradient errors (sigma0 / alpha / t_r)",
                "meets both",
                "steps/cycle (ellipse)",
                "simulate, first call [s]",
                "simulate, warm [ms/cycle]",
                "simulate_final, warm [ms/cycle]",
            ],
        )
    )
    save_json("choose_default", {"cycles": a.cycles, "target_nm": a.target_nm, "results": out})
    return 0


if __name__ == "__main__":
    sys.exit(main())
