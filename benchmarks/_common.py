"""Shared helpers of the benchmarks: timing, the C RK4 floor, references, tables.

Timings are the minimum over repeats (the machine is shared: the minimum is the least
disturbed run). Accuracy is the final-x1 error against a tight reference solve
(diffrax Dopri8 at rtol = atol = 1e-12 on the scaled state, which agrees with the
independent scipy Radau integration of tests/reference.py to ~2e-4 nm after 10 cycles).
"""

from __future__ import annotations

import ctypes
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "tests"))  # tests/reference.py: the scipy integration
CACHE = Path(os.environ.get("IDM_BENCH_CACHE", Path.home() / ".cache" / "idm_jax" / "bench"))

import jax  # noqa: E402

import idm_jax as I  # noqa: E402
from idm_jax import waveforms as W  # noqa: E402


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    flags = ""
    try:
        txt = open("/proc/cpuinfo").read()
        flags = "AVX-512" if "avx512f" in txt else ("AVX2" if "avx2" in txt else "")
    except OSError:
        pass
    return (
        f"{cpu} ({flags}), {os.cpu_count()} cores, jax {jax.__version__} "
        f"({jax.default_backend()}), Python {platform.python_version()}"
    )


def block(x):
    return jax.block_until_ready(x)


def timeit(fn, repeats=3, warmup=True):
    """(first-call seconds, min over `repeats` warm calls in seconds, last result)."""
    t0 = time.perf_counter()
    out = block(fn())
    first = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = block(fn())
        best = min(best, time.perf_counter() - t0)
    return first, best, out


def time_min(fn, repeats=3):
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


# -- reference ----------------------------------------------------------------------------

REF_CONFIG = I.SolverConfig(
    solver=__import__("diffrax").Dopri8(), rtol=1e-12, atol=1e-12, max_steps_per_ms=3000
)


def reference_x1(params: I.IDMParams, shape: str, cycles: int) -> float:
    """Final x1 [m] of a tight Dopri8 solve (cached on disk by parameters and cycles)."""
    key = json.dumps([shape, cycles, params.to_floats()], sort_keys=True)
    CACHE.mkdir(parents=True, exist_ok=True)
    f = CACHE / "references.json"
    db = json.loads(f.read_text()) if f.exists() else {}
    if key not in db:
        w = W.ellipse() if shape == "ellipse" else W.triangle()
        tr = I.simulate_final(params, w, cycles, config=REF_CONFIG)
        db[key] = float(tr.x1[-1])
        f.write_text(json.dumps(db))
    return db[key]


# -- the C floor ---------------------------------------------------------------------------

_LIB = None


def c_floor():
    """Compile benchmarks/rk4_floor.c with the system's `cc` and load it (None if no cc)."""
    global _LIB
    if _LIB is not None:
        return _LIB
    cc = shutil.which(os.environ.get("CC", "cc"))
    if cc is None:
        return None
    so = Path(tempfile.mkdtemp(prefix="idm_rk4_")) / "rk4_floor.so"
    cmd = [
        cc,
        "-O3",
        "-march=native",
        "-ffp-contract=fast",
        "-shared",
        "-fPIC",
        str(HERE / "rk4_floor.c"),
        "-o",
        str(so),
        "-lm",
    ]
    subprocess.run(cmd, check=True)
    lib = ctypes.CDLL(str(so))
    dp = ctypes.POINTER(ctypes.c_double)
    lib.idm_rk4.argtypes = [
        dp,
        ctypes.c_double,
        ctypes.c_double,
        ctypes.c_double,
        ctypes.c_int,
        ctypes.c_int,
        ctypes.c_int,
        dp,
    ]
    lib.idm_rk4.restype = None
    lib.cmd = " ".join(cmd[:5])
    _LIB = lib
    return lib


def c_params(p: I.IDMParams) -> np.ndarray:
    f = p.to_floats()
    return np.array(
        [
            f["c_p"],
            f["d33"],
            f["k_p"],
            f["m1"],
            f["m2"],
            f["mu_s"] * f["N"],
            f["mu_k"] * f["N"],
            f["sigma0"],
            f["v_s"],
            f["sigma1"],
            f["sigma2"],
            f["n"],
            f["alpha"],
            f["beta"],
            f["gamma"],
        ],
        dtype=float,
    )


def c_rk4_x1(p: I.IDMParams, shape: str, cycles: int, n_per_cycle: int) -> float:
    lib = c_floor()
    P = c_params(p)
    y = np.zeros(6)
    dp = ctypes.POINTER(ctypes.c_double)
    lib.idm_rk4(
        P.ctypes.data_as(dp),
        100.0,
        3e-3,
        5e-4,
        int(shape == "ellipse"),
        int(cycles),
        int(n_per_cycle),
        y.ctypes.data_as(dp),
    )
    return float(y[0])


# -- scipy ---------------------------------------------------------------------------------


def scipy_x1(p: I.IDMParams, shape: str, cycles: int, method: str, rtol: float) -> float:
    """scipy solve_ivp with the Python right-hand side of tests/reference.py."""
    from reference import integrate

    over = {
        k: v
        for k, v in p.to_floats().items()
        if k
        in (
            "c_p",
            "d33",
            "k_p",
            "m1",
            "m2",
            "m_p",
            "n",
            "mu_s",
            "mu_k",
            "N",
            "sigma0",
            "v_s",
            "sigma1",
            "sigma2",
            "alpha",
            "beta",
            "gamma",
        )
    }
    _, y = integrate(shape, "forward", cycles, method=method, rtol=rtol, atol_scale=rtol, **over)
    return float(y[-1, 0])


# -- tables --------------------------------------------------------------------------------


def table(rows, headers) -> str:
    cells = [[str(h) for h in headers]] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    line = lambda r: "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |"  # noqa: E731
    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(cells[0]), sep] + [line(r) for r in cells[1:]])


def save_json(name: str, data) -> Path:
    out = HERE / "results"
    out.mkdir(exist_ok=True)
    f = out / f"{name}.json"
    f.write_text(json.dumps({"machine": machine(), **data}, indent=1, default=float))
    return f


# -- the lab's own fit: scipy least_squares around solve_ivp with a Python right-hand side


def rig_x_python(p: dict, ts, V_max=100.0, T=3e-3, t_r=5e-4, method="LSODA", rtol=1e-8):
    """x_p of the fixed-body rig (eq. 6) at the sample times `ts` [s] under the forward
    ellipse drive: scipy ``solve_ivp`` with the numpy right-hand side of
    tests/reference.py, one solve per drive segment (the quarter ellipse in theta, where
    t = t0 + a sin theta, so its infinite end slope is integrated exactly), dense output
    at the samples. What a lab writes around scipy; `p` holds the parameter symbols."""
    from reference import DEFAULTS, _segments, rhs_fixed
    from scipy.integrate import solve_ivp

    P = {**DEFAULTS, **p}
    ts = np.asarray(ts, dtype=float)
    scale = np.array([1e-6, 1e-3, 1e-6])
    y = np.zeros(3)
    out = np.zeros(ts.size)
    cycles = int(np.ceil(ts[-1] / T - 1e-9))
    for k in range(cycles):
        t0 = k * T
        for kind, dur, V0, V1 in _segments("ellipse", "forward", V_max, T, t_r):
            sel = (ts >= t0) & (ts <= t0 + dur)
            if kind == "lin":
                slope = (V1 - V0) / dur

                def f(t, u, t0=t0, V0=V0, slope=slope):
                    return rhs_fixed(u * scale, V0 + slope * (t - t0), slope, P) / scale

                span, at = (t0, t0 + dur), ts[sel]
            else:

                def f(th, u, dur=dur):
                    return (
                        rhs_fixed(
                            u * scale,
                            V_max * np.cos(th),
                            -V_max * np.sin(th),
                            P,
                            dt=dur * np.cos(th),
                        )
                        / scale
                    )

                span = (0.0, np.pi / 2)
                at = np.arcsin(np.clip((ts[sel] - t0) / dur, 0.0, 1.0))
            sol = solve_ivp(
                f, span, y / scale, method=method, rtol=rtol, atol=rtol, dense_output=True
            )
            if not sol.success:
                raise RuntimeError(sol.message)
            if at.size:
                out[sel] = sol.sol(at)[0] * scale[0]
            y = sol.y[:, -1] * scale
            t0 += dur
    return out
