"""Compile once: no recompilation across calls with the same shapes, and the CLI's
persistent compilation cache makes the second `idm simulate` skip compiling."""

import os
import subprocess
import sys
import time

import numpy as np

import idm_jax as I
from idm_jax import waveforms as W
from idm_jax._simulate import _simulate_final_jit, _simulate_jit

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_simulate_compiles_once_for_new_parameter_and_waveform_values():
    ts = np.linspace(0.0, 3e-3, 11)
    I.simulate(I.IDMParams(alpha=0.0), W.ellipse(), 1, ts=ts)
    n0 = _simulate_jit._cache_size()
    for k, (s0, v) in enumerate([(8e5, 90.0), (1.2e6, 70.0), (1e6, 100.0)]):
        tr = I.simulate(I.IDMParams(alpha=0.1 * k, sigma0=s0), W.ellipse(V_max=v), 1,
                        ts=ts + 0.0)
        assert np.isfinite(float(tr.x1[-1]))
    assert _simulate_jit._cache_size() == n0  # same shapes: no new trace, no new compile


def test_simulate_final_compiles_once_per_cycle_count():
    I.simulate_final(I.IDMParams(alpha=0.0), W.triangle(), 1)
    n0 = _simulate_final_jit._cache_size()
    I.simulate_final(I.IDMParams(alpha=0.0, sigma0=2e6), W.triangle(V_max=50.0), 1)
    assert _simulate_final_jit._cache_size() == n0
    I.simulate_final(I.IDMParams(alpha=0.0), W.triangle(), 3)  # a static cycle count
    n3 = _simulate_final_jit._cache_size()
    assert n3 <= n0 + 1  # at most one new compile (none if another test compiled it)
    I.simulate_final(I.IDMParams(alpha=0.1), W.triangle(V_max=120.0), 3)
    assert _simulate_final_jit._cache_size() == n3


def test_batched_simulation_compiles_once_per_batch_shape():
    from idm_jax._sharding import _run_sharded

    ps = [I.IDMParams(alpha=0.0, sigma0=s) for s in (8e5, 1e6, 1.2e6)]
    I.simulate_batch(ps, W.ellipse(), 1)
    n0 = _run_sharded._cached._cache_size() if hasattr(_run_sharded, "_cached") else None
    t0 = time.perf_counter()
    I.simulate_batch([p.replace(alpha=0.2) for p in ps], W.ellipse(V_max=80.0), 1)
    warm = time.perf_counter() - t0
    if n0 is not None:
        assert _run_sharded._cached._cache_size() == n0
    assert warm < 5.0  # a warm call runs, it does not compile (compiling takes ~5-10 s)


def _cli(cache_dir, out):
    env = {**os.environ, "IDM_JAX_CACHE_DIR": str(cache_dir)}
    code = (
        "import sys, time, jax\n"
        "from jax._src import monitoring\n"
        "n = {'compile': 0, 'hit': 0}\n"
        "def on(event, *a, **k):\n"
        "    if event == '/jax/compilation_cache/cache_hits': n['hit'] += 1\n"
        "    if event == '/jax/compilation_cache/compile_requests_use_cache': n['compile'] += 1\n"
        "monitoring.register_event_listener(on)\n"
        "d = [0.0]\n"
        "def dur(event, secs, **k):\n"
        "    if 'backend_compile' in event: d[0] = max(d[0], secs)\n"
        "monitoring.register_event_duration_secs_listener(dur)\n"
        "from idm_jax.cli import main\n"
        "t0 = time.perf_counter()\n"
        f"rc = main(['simulate', '--cycles', '2', '--set', 'alpha=0', '--out', {str(out)!r}])\n"
        "print('RESULT', rc, n['compile'], n['hit'], time.perf_counter() - t0, d[0])\n"
    )
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT")][-1].split()
    return int(line[1]), int(line[2]), int(line[3]), float(line[4]), float(line[5])


def test_second_cli_simulate_loads_compiled_code_from_the_persistent_cache(tmp_path):
    cache = tmp_path / "cache"
    rc1, req1, hit1, t1, c1 = _cli(cache, tmp_path / "a.csv")
    assert rc1 == 0 and hit1 == 0 and req1 > 0
    # the first run compiles the solve; the cache keeps whatever took >= 0.1 s
    assert any(cache.iterdir())  # ... and writes it to the persistent cache
    rc2, req2, hit2, t2, c2 = _cli(cache, tmp_path / "b.csv")
    assert rc2 == 0 and hit2 >= 1
    # the second run loads the solve: what it still compiles are tiny helper kernels
    # below the cache's 0.1 s threshold (no absolute bound on the first run's compile:
    # a faster machine compiles faster, CI measured 0.96 s)
    assert c2 < 0.5 * c1, f"the second run still compiled for {c2:.2f} s (first {c1:.2f} s)"
    assert c2 < 0.25, f"the second run still compiled for {c2:.2f} s"
    assert t2 < t1
