"""Simulation benchmark (issue 7 item 1, issue 2 item 11).

Forward ellipse drive, 10 and 100 cycles (1000 with --long): idm_jax against scipy
solve_ivp (LSODA, Radau) and a fixed-step RK4 written in C (rk4_floor.c, compiled here
with `cc`), all at the same final-x1 accuracy: the C RK4 and scipy walk a ladder of
settings from loose to tight and are timed at the first one whose final-x1 error against
the reference is within --target-nm; idm_jax runs every candidate (Tsit5, Dopri5 and
Dopri8 unrolled, several tolerances) and is timed at the fastest within the target.

The scipy peer is the fastest right-hand side a careful user writes in Python: the same
equations and drive handling as tests/reference.py (ellipse drive integrated in theta on
its quarter ellipse, Leuven friction with the Stribeck curve, Bouc-Wen hysteresis,
the same scaled state and tolerances) in plain Python floats: the `math` module, the
state unpacked with ``tolist()``, constants bound once, a list returned, no numpy inside
the call. It returns the same numbers as tests/reference.py's numpy right-hand side (the
peer of earlier runs, checked at start-up on random states; --reference-rhs times it
beside) in a fraction of the time per call, so that solve_ivp's own per-step work is most
of the solve. It walks the same accuracy ladder against the same reference, and the
ratios are printed against it.
numba is not installed in this project's environment (nor a dependency), so the peer is
not JIT-compiled: what a user gets from scipy without another compiler.

Also: idm_jax at its default tolerances, `simulate` with 100 samples per cycle, compile
time of each entry point (first call and warm) and of the CLI with a cold and a warm
persistent compilation cache. (The vmapped batch of 1024 parameter sets of issue 2
item 11 is in bench_batch.py.)

    python benchmarks/bench_simulate.py [--long] [--target-nm 1.0] [--alpha 0]
        [--reference-rhs] [--repeats 3] [--no-compile]
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import (
    ROOT,
    I,
    W,
    c_floor,
    c_rk4_x1,
    machine,
    reference_x1,
    save_json,
    scipy_x1,
    table,
    time_min,
    timeit,
)
from scipy.integrate import solve_ivp

_U = I.UnrolledTsit5()  # diffrax's Tsit5 with its stages unrolled (idm_jax._unrolled)
_PI = dict(pcoeff=0.4, icoeff=0.3)
# every candidate is run; the fastest within the accuracy target is timed against the
# peers (the C RK4 and scipy walk their ladders to the first setting within it)
JAX_LADDER = [
    # "Tsit5" = idm_jax.UnrolledTsit5 here; the package's default (SolverConfig(): the
    # unrolled Dopri8 at 1e-6 with PI control) is timed below as "defaults"
    (
        "FAST_SOLVER tolerances (Tsit5, rtol=atol=1e-6, PI 0.4/0.3)",
        I.SolverConfig(solver=_U, rtol=1e-6, atol=1e-6, **_PI),
    ),
    ("Tsit5, rtol=atol=3e-7, PI 0.4/0.3", I.SolverConfig(solver=_U, rtol=3e-7, atol=3e-7, **_PI)),
    ("Tsit5, rtol=atol=1e-7, PI 0.4/0.3", I.SolverConfig(solver=_U, rtol=1e-7, atol=1e-7, **_PI)),
    (
        "Tsit5, rtol=atol=1e-8, I",
        I.SolverConfig(solver=_U, rtol=1e-8, atol=1e-8, pcoeff=0.0, icoeff=1.0),
    ),
    (
        "Dopri5, rtol=atol=1e-6, PI 0.4/0.3",
        I.SolverConfig(solver=I.UnrolledDopri5(), rtol=1e-6, atol=1e-6, **_PI),
    ),
    (
        "Dopri8, rtol=atol=3e-6, I",
        I.SolverConfig(solver=I.UnrolledDopri8(), rtol=3e-6, atol=3e-6, pcoeff=0.0, icoeff=1.0),
    ),
    (
        "Dopri8, rtol=atol=1e-6, I",
        I.SolverConfig(solver=I.UnrolledDopri8(), rtol=1e-6, atol=1e-6, pcoeff=0.0, icoeff=1.0),
    ),
    ("Dopri8, rtol=atol=1e-6, PI 0.4/0.3 (the default)", I.SolverConfig()),
]
SCIPY_LADDER = [1e-6, 3e-7, 1e-7, 3e-8, 1e-8, 3e-9, 1e-9, 3e-10, 1e-10, 1e-11]
C_LADDER = [
    500,
    750,
    1000,
    1500,
    2000,
    3000,
    4000,
    6000,
    8000,
    12000,
    16000,
    24000,
    32000,
    48000,
    64000,
]


# -- the scipy peer: plain-Python right-hand side -------------------------------------

_SCALE = (1e-6, 1e-3, 1e-6, 1e-3, 1e-6, 1e-6)  # tests/reference.py's scaled state


def plain_field(p: I.IDMParams):
    """The stepping model's right-hand side in plain Python floats (tests/reference.py's
    ``rhs_stepping`` on the scaled state, term for term): ``f(u, V, dV, dt)``, `u` the
    scaled state (a list of floats), dV = dV/dvar and dt = dt/dvar."""
    f = p.to_floats()
    c_p, d33, k_p, m1, m2 = f["c_p"], f["d33"], f["k_p"], f["m1"], f["m2"]
    Fs, Fc = f["mu_s"] * f["N"], f["mu_k"] * f["N"]
    n, v_s, sigma0, sigma1, sigma2 = f["n"], f["v_s"], f["sigma0"], f["sigma1"], f["sigma2"]
    alpha, beta, gamma = f["alpha"], f["beta"], f["gamma"]
    s0, s1, s2, s3, s4, s5 = _SCALE
    exp = math.exp

    def field(u, V, dV, dt):
        x1, v1, x2, v2, h, z = u[0] * s0, u[1] * s1, u[2] * s2, u[3] * s3, u[4] * s4, u[5] * s5
        av1 = abs(v1)
        g = Fc + (Fs - Fc) * exp(-((av1 / v_s) ** 2))
        Fh = sigma0 * z
        sgn = (Fh > 0.0) - (Fh < 0.0)
        zdot = v1 - av1 * sgn * abs(Fh / g) ** n
        Ff = Fh + sigma1 * zdot + sigma2 * v1
        Fp = k_p * d33 * V
        inner = -c_p * (v1 - v2) - k_p * (x1 - x2) + (Fp - k_p * h)
        a1 = (inner - Ff) / m1
        a2 = -inner / m2
        dh = alpha * d33 * dV - beta * abs(dV) * h - gamma * dV * abs(h)
        return [
            v1 * dt / s0,
            a1 * dt / s1,
            v2 * dt / s2,
            a2 * dt / s3,
            dh / s4,
            zdot * dt / s5,
        ]

    return field


def scipy_plain_x1(p: I.IDMParams, cycles: int, method: str, rtol: float) -> float:
    """Final x1 [m] under the forward ellipse drive (100 V, T = 3 ms, t_r = 0.5 ms):
    solve_ivp per drive segment as tests/reference.py integrates it (the linear rise in
    t, the quarter ellipse in theta with t = t0 + a sin theta, V = V_max cos theta),
    rtol = atol on the scaled state, with :func:`plain_field`."""
    field = plain_field(p)
    V_max, T, t_r = 100.0, 3e-3, 5e-4
    a = T - t_r
    slope = V_max / t_r
    cos, sin = math.cos, math.sin

    def rise(t, u, t0=0.0):
        return field(u.tolist(), slope * (t - t0), slope, 1.0)

    def fall(th, u):
        return field(u.tolist(), V_max * cos(th), -V_max * sin(th), a * cos(th))

    u = np.zeros(6)
    for k in range(cycles):
        t0 = k * T
        for fun, span in (
            (lambda t, u, t0=t0: rise(t, u, t0), (t0, t0 + t_r)),
            (fall, (0.0, math.pi / 2)),
        ):
            sol = solve_ivp(fun, span, u, method=method, rtol=rtol, atol=rtol)
            if not sol.success:
                raise RuntimeError(sol.message)
            u = sol.y[:, -1]
    return float(u[0] * _SCALE[0])


def check_plain_rhs(p: I.IDMParams, n_points: int = 2000, seed: int = 0) -> float:
    """Largest relative difference between :func:`plain_field` and tests/reference.py's
    numpy right-hand side over random states and drive values (the same equations:
    rounding only)."""
    from reference import DEFAULTS, rhs_stepping

    P = {**DEFAULTS, **{k: v for k, v in p.to_floats().items() if k in DEFAULTS}}
    field = plain_field(p)
    scale = np.asarray(_SCALE)
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(n_points):
        u = rng.normal(size=6) * np.array([50, 200, 50, 200, 20, 1e-2])
        V, dV, dt = rng.uniform(0, 100), rng.normal() * 2e5, rng.uniform(0, 3e-3)
        ref = rhs_stepping(u * scale, V, dV, P, dt=dt) / scale
        got = np.asarray(field(u.tolist(), V, dV, dt))
        worst = max(worst, float(np.max(np.abs(got - ref) / (np.abs(ref) + 1e-300))))
    return worst


PLAIN = "scipy LSODA, plain-Python right-hand side"


def walk(ladder, run, ref, target, start=0):
    """First ladder entry (from `start`) whose |x1 - ref| <= target: (index, err, tries)."""
    tries = []
    for i in range(start, len(ladder)):
        x1 = run(ladder[i])
        err = abs(x1 - ref)
        tries.append((i, err))
        if err <= target:
            return i, err, tries
    return len(ladder) - 1, err, tries


def bench_cycles(p, cycles, target, repeats, radau, start, reference_rhs=False):
    w = W.ellipse()
    ref = reference_x1(p, "ellipse", cycles)
    rows, res = [], {}

    # the call a user writes: simulate(params, waveform, cycles), every default
    _, bu, tru = timeit(lambda: I.simulate(p, w, cycles).x1, repeats)
    erru = abs(float(tru[-1]) - ref)
    res["jax_user_default"] = dict(s=bu, err_nm=erru * 1e9)
    rows.append(
        [
            "**idm_jax simulate(p, w, cycles): the user's default path**",
            "SolverConfig(), 100 samples/cycle",
            f"{bu:.4f}",
            f"{bu / cycles * 1e3:.3f}",
            f"{erru * 1e9:.3f}",
            "",
        ]
    )

    # idm_jax: simulate_final (only the end state is kept)
    def run_jax(cfg):
        return float(I.simulate_final(p, w, cycles, config=cfg).x1[-1])

    tried = []
    for cname, ccfg in JAX_LADDER:
        e = abs(run_jax(ccfg) - ref)
        _, b, tr = timeit(lambda: I.simulate_final(p, w, cycles, config=ccfg), repeats)
        tried.append((cname, ccfg, e, b, int(tr.num_steps)))
        rows.append(
            [
                "idm_jax simulate_final (candidate)",
                cname,
                f"{b:.4f}",
                f"{b / cycles * 1e3:.3f}",
                f"{e * 1e9:.3f}",
                f"{int(tr.num_steps) / cycles:.0f} steps/cycle"
                + ("" if e <= target else ", misses the target"),
            ]
        )
    ok = [t for t in tried if t[2] <= target] or [min(tried, key=lambda t: t[2])]
    name, cfg, err, best, steps = min(ok, key=lambda t: t[3])
    res["jax"] = dict(
        setting=name,
        s=best,
        err_nm=err * 1e9,
        steps=steps,
        tried=[(t[0], t[2] * 1e9, t[3]) for t in tried],
    )
    rows.append(
        [
            "**idm_jax simulate_final (fastest within the target)**",
            name,
            f"{best:.4f}",
            f"{best / cycles * 1e3:.3f}",
            f"{err * 1e9:.3f}",
            f"{steps / cycles:.0f} steps/cycle",
        ]
    )
    # the same setting with diffrax's own solver (stages in an inner while loop), in
    # this run: what unrolling the stages saves per step
    import diffrax
    import equinox as eqx

    rolled = {
        I.UnrolledTsit5: diffrax.Tsit5,
        I.UnrolledDopri5: diffrax.Dopri5,
        I.UnrolledDopri8: diffrax.Dopri8,
    }.get(type(cfg.solver), type(cfg.solver))
    cfg_dx = eqx.tree_at(lambda c: c.solver, cfg, rolled())
    _, bx, trx = timeit(lambda: I.simulate_final(p, w, cycles, config=cfg_dx), repeats)
    errx = abs(float(trx.x1[-1]) - ref)
    res["jax_diffrax_tsit5"] = dict(s=bx, err_nm=errx * 1e9, steps=int(trx.num_steps))
    rows.append(
        [
            f"idm_jax simulate_final, diffrax.{rolled.__name__} (stages rolled)",
            name,
            f"{bx:.4f}",
            f"{bx / cycles * 1e3:.3f}",
            f"{errx * 1e9:.3f}",
            f"{int(trx.num_steps) / cycles:.0f} steps/cycle",
        ]
    )
    # the same setting with the exponents left general (idm_jax._fold off): what
    # compiling the ellipse's exact p = 2 and LuGre's n = 1 into the solve saves
    import idm_jax._fold as _fold

    _fold.ENABLED = False
    try:
        _, bg, trg = timeit(lambda: I.simulate_final(p, w, cycles, config=cfg), repeats)
    finally:
        _fold.ENABLED = True
    errg = abs(float(trg.x1[-1]) - ref)
    res["jax_general"] = dict(s=bg, err_nm=errg * 1e9, steps=int(trg.num_steps))
    rows.append(
        [
            "idm_jax simulate_final, exponents not folded",
            name,
            f"{bg:.4f}",
            f"{bg / cycles * 1e3:.3f}",
            f"{errg * 1e9:.3f}",
            f"{int(trg.num_steps) / cycles:.0f} steps/cycle",
        ]
    )
    # the default tolerances, and simulate() with 100 samples per cycle
    _, bd, trd = timeit(lambda: I.simulate_final(p, w, cycles), repeats)
    errd = abs(float(trd.x1[-1]) - ref)
    res["jax_default"] = dict(s=bd, err_nm=errd * 1e9, steps=int(trd.num_steps))
    rows.append(
        [
            "idm_jax simulate_final",
            "defaults (SolverConfig(): Dopri8 unrolled, 1e-6, PI)",
            f"{bd:.4f}",
            f"{bd / cycles * 1e3:.3f}",
            f"{errd * 1e9:.3f}",
            f"{int(trd.num_steps) / cycles:.0f} steps/cycle",
        ]
    )
    _, bs, trs = timeit(lambda: I.simulate(p, w, cycles, n_per_cycle=100, config=cfg).x1, repeats)
    res["jax_samples"] = dict(s=bs)
    rows.append(
        [
            "idm_jax simulate, 100 samples/cycle",
            name,
            f"{bs:.4f}",
            f"{bs / cycles * 1e3:.3f}",
            f"{abs(float(trs[-1]) - ref) * 1e9:.3f}",
            "",
        ]
    )

    # C RK4 floor
    if c_floor() is not None:
        ic, errc, _ = walk(
            C_LADDER, lambda n: c_rk4_x1(p, "ellipse", cycles, n), ref, target, start.get("c", 0)
        )
        n = C_LADDER[ic]
        bc, _ = time_min(lambda: c_rk4_x1(p, "ellipse", cycles, n), repeats)
        res["c_rk4"] = dict(n_per_cycle=n, s=bc, err_nm=errc * 1e9)
        rows.append(
            [
                "C fixed-step RK4 (cc -O3 -march=native)",
                f"{n} steps/cycle",
                f"{bc:.4f}",
                f"{bc / cycles * 1e3:.3f}",
                f"{errc * 1e9:.3f}",
                "",
            ]
        )
        start["c"] = ic

    # scipy: the plain-Python right-hand side (the peer), and with --reference-rhs the
    # numpy one of tests/reference.py; each walks the ladder against the same reference
    peers = [("LSODA", "plain"), ("Radau", "plain")]
    if reference_rhs:
        peers.append(("LSODA", "reference"))
    for method, rhs in peers:
        if method == "Radau" and not radau:
            continue
        key = method if rhs == "plain" else f"{method}_reference_rhs"
        t_of = {}

        def x1_of(rtol, method=method, rhs=rhs):
            if rhs == "plain":
                return scipy_plain_x1(p, cycles, method, rtol)
            return scipy_x1(p, "ellipse", cycles, method, rtol)

        def run_sp(rtol, x1_of=x1_of):
            t0 = time.perf_counter()
            x = x1_of(rtol)
            t_of[rtol] = time.perf_counter() - t0
            return x

        isp, errs, _ = walk(SCIPY_LADDER, run_sp, ref, target, start.get(key, 0))
        rtol = SCIPY_LADDER[isp]
        bsp = t_of[rtol]
        if repeats > 1 and bsp < 20:
            b2, _ = time_min(lambda: x1_of(rtol), 1)
            bsp = min(bsp, b2)
        res[key] = dict(rtol=rtol, s=bsp, err_nm=errs * 1e9, rhs=rhs)
        label = (
            f"scipy {method}, plain-Python right-hand side"
            if rhs == "plain"
            else f"scipy {method}, numpy right-hand side of tests/reference.py"
        )
        rows.append(
            [
                f"**{label}**" if key == "LSODA" else label,
                f"rtol=atol={rtol:g} (scaled state)",
                f"{bsp:.3f}",
                f"{bsp / cycles * 1e3:.3f}",
                f"{errs * 1e9:.3f}",
                "the peer of the ratios" if key == "LSODA" else "",
            ]
        )
        start[key] = isp
    return rows, res


def compile_times():
    """First call (trace + compile + run) and warm call of each entry point."""
    p, w = I.IDMParams(alpha=0.0), W.ellipse()
    rows, out = [], {}
    for name, fn in [
        ("simulate(10 cycles, 100 samples/cycle)", lambda: I.simulate(p, w, 10).x1),
        ("simulate_final(10 cycles)", lambda: I.simulate_final(p, w, 10).x1),
        ("simulate_fixed_body(10 cycles)", lambda: I.simulate_fixed_body(p, w, 10).xp),
    ]:
        first, warm, _ = timeit(fn, 3)
        out[name] = dict(first_s=first, warm_s=warm)
        rows.append([name, f"{first:.2f}", f"{warm:.4f}"])
    # the CLI: a cold and a warm persistent compilation cache (fresh processes)
    idm = [sys.executable, "-m", "idm_jax"]
    with tempfile.TemporaryDirectory() as d:
        env = {**os.environ, "IDM_JAX_CACHE_DIR": str(Path(d) / "cache")}
        times = []
        for k in range(2):
            t0 = time.perf_counter()
            subprocess.run(
                idm + ["simulate", "--cycles", "10", "--out", str(Path(d) / f"o{k}.csv")],
                check=True,
                env=env,
                capture_output=True,
                cwd=ROOT,
            )
            times.append(time.perf_counter() - t0)
        env["IDM_JAX_CACHE_DIR"] = "off"
        t0 = time.perf_counter()
        subprocess.run(
            idm + ["simulate", "--cycles", "10", "--out", str(Path(d) / "o2.csv")],
            check=True,
            env=env,
            capture_output=True,
            cwd=ROOT,
        )
        t_off = time.perf_counter() - t0
    out["cli"] = dict(cold_cache_s=times[0], warm_cache_s=times[1], no_cache_s=t_off)
    rows.append(["`idm simulate --cycles 10` (whole process), cold cache", f"{times[0]:.2f}", ""])
    rows.append(["`idm simulate --cycles 10` (whole process), warm cache", f"{times[1]:.2f}", ""])
    rows.append(["`idm simulate --cycles 10` (whole process), cache off", f"{t_off:.2f}", ""])
    return rows, out


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--long", action="store_true", help="add 1000 cycles, and Radau at 100")
    ap.add_argument("--target-nm", type=float, default=1.0, help="final-x1 accuracy to match")
    ap.add_argument("--alpha", type=float, default=0.0, help="Bouc-Wen alpha (default 0: off)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-compile", action="store_true", help="skip the compile-time section")
    ap.add_argument(
        "--reference-rhs",
        action="store_true",
        help="also time scipy LSODA with the numpy right-hand side of tests/reference.py "
        "(the slower peer of earlier runs)",
    )
    a = ap.parse_args(argv)
    p = I.IDMParams(alpha=a.alpha)
    print(f"# bench_simulate on {machine()}")
    print(
        f"forward ellipse, alpha={a.alpha}, accuracy target {a.target_nm} nm on final x1; "
        f"times are the min of {a.repeats} runs (seconds)"
    )
    drift = check_plain_rhs(p)
    print(
        f"the peer ({PLAIN}) evaluates tests/reference.py's equations: largest relative "
        f"difference {drift:.1e} over 2000 random states\n"
    )
    if drift > 1e-12:
        raise SystemExit("the plain-Python right-hand side disagrees with tests/reference.py")
    cycles_list = [10, 100] + ([1000] if a.long else [])
    target = a.target_nm * 1e-9
    all_res, start, ratios = {}, {}, []
    for cycles in cycles_list:
        radau = cycles <= 10 or (a.long and cycles <= 100)
        rows, res = bench_cycles(p, cycles, target, a.repeats, radau, start, a.reference_rhs)
        all_res[cycles] = res
        print(f"## {cycles} cycles")
        print(table(rows, ["method", "setting", "time [s]", "ms/cycle", "err [nm]", "note"]))
        print()
        t = res["jax"]["s"]
        tu = res["jax_user_default"]["s"]
        td = res["jax_default"]["s"]
        sp = {m: res[m]["s"] for m in ("LSODA", "Radau") if m in res}
        best_sp = min(sp.values())
        c = res.get("c_rk4", {}).get("s", np.nan)
        ref_rhs = res.get("LSODA_reference_rhs", {}).get("s")
        ratios.append(
            [
                cycles,
                f"{tu / cycles * 1e3:.3f}",
                f"{sp['LSODA'] / tu:.1f}x (target >= 25x)",
                f"{td / c:.2f}x (target <= 2x)",
                f"{t / cycles * 1e3:.3f}",
                f"{sp['LSODA'] / t:.1f}x (target >= 20x)",
                f"{sp['Radau'] / t:.1f}x" if "Radau" in sp else "-",
                f"{best_sp / t:.1f}x",
                *([f"{ref_rhs / t:.1f}x"] if a.reference_rhs else []),
                f"{t / c:.2f}x (target < 1x)",
            ]
        )
    print(f"## ratios (same run, same accuracy; the peer: {PLAIN})")
    print(
        table(
            ratios,
            [
                "cycles",
                "default simulate ms/cycle",
                f"{PLAIN} / default simulate",
                "default simulate_final / C RK4",
                "fastest idm_jax ms/cycle",
                f"{PLAIN} / fastest",
                "Radau (plain) / fastest",
                "faster scipy / fastest",
                *(["LSODA, tests/reference.py rhs / idm_jax"] if a.reference_rhs else []),
                "fastest idm_jax / C RK4",
            ],
        )
    )
    out = {
        "simulate": all_res,
        "target_nm": a.target_nm,
        "alpha": a.alpha,
        "scipy_peer": PLAIN,
        "peer_rhs_max_rel_diff": drift,
    }
    if not a.no_compile:
        rows, ct = compile_times()
        print("\n## compile time: first call (trace+compile+run) and warm call [s]")
        print(table(rows, ["entry point", "first", "warm"]))
        out["compile"] = ct
    print(f"\nwrote {save_json('bench_simulate', out)}")


if __name__ == "__main__":
    main()
