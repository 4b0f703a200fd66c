"""Compile once: no recompilation across calls with the same shapes, and the CLI's
persistent compilation cache makes the second `idm simulate` skip compiling.

Counted, never timed: compilations are counted through ``jax.monitoring`` events and
the jitted functions' cache sizes, cache use through the persistent cache's hit and
miss events and its directory (a faster or slower machine gives the same counts)."""

import contextlib
import os
import subprocess
import sys

import jax
import numpy as np

import idm_jax as I
from idm_jax import waveforms as W
from idm_jax._simulate import _simulate_final_jit, _simulate_jit

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BACKEND_COMPILE = "/jax/core/compile/backend_compile_duration"


@contextlib.contextmanager
def count_compiles():
    """How many XLA compilations run inside the block (jax.monitoring events)."""
    n = {"compiles": 0}

    def on(event, secs, **kw):
        if event == BACKEND_COMPILE:
            n["compiles"] += 1

    jax.monitoring.register_event_duration_secs_listener(on)
    try:
        yield n
    finally:
        jax.monitoring.unregister_event_duration_listener(on)


def test_simulate_compiles_once_for_new_parameter_and_waveform_values():
    ts = np.linspace(0.0, 3e-3, 11)
    I.simulate(I.IDMParams(alpha=0.0), W.ellipse(), 1, ts=ts)
    n0 = _simulate_jit._cache_size()
    for k, (s0, v) in enumerate([(8e5, 90.0), (1.2e6, 70.0), (1e6, 100.0)]):
        tr = I.simulate(I.IDMParams(alpha=0.1 * k, sigma0=s0), W.ellipse(V_max=v), 1, ts=ts + 0.0)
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
    with count_compiles() as first:
        I.simulate_batch(ps, W.ellipse(), 1)
    n0 = _run_sharded._cached._cache_size() if hasattr(_run_sharded, "_cached") else None
    with count_compiles() as warm:
        I.simulate_batch([p.replace(alpha=0.2) for p in ps], W.ellipse(V_max=80.0), 1)
    if n0 is not None:
        assert _run_sharded._cached._cache_size() == n0
    # a warm call with new values of the same shapes runs, it compiles nothing (the
    # first call compiled the solve, unless another test had)
    assert warm["compiles"] == 0, f"the warm call compiled {warm['compiles']} time(s)"
    assert first["compiles"] >= warm["compiles"]


def _cli(cache_dir, out):
    # every compilation is written to the cache (no minimum compile time: what is
    # cached does not depend on how fast this machine compiles)
    env = {
        **os.environ,
        "IDM_JAX_CACHE_DIR": str(cache_dir),
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
    }
    code = (
        "import sys, jax\n"
        "n = {'request': 0, 'hit': 0, 'miss': 0}\n"
        "def on(event, *a, **k):\n"
        "    if event == '/jax/compilation_cache/cache_hits': n['hit'] += 1\n"
        "    if event == '/jax/compilation_cache/cache_misses': n['miss'] += 1\n"
        "    if event == '/jax/compilation_cache/compile_requests_use_cache': n['request'] += 1\n"
        "jax.monitoring.register_event_listener(on)\n"
        "from idm_jax.cli import main\n"
        f"rc = main(['simulate', '--cycles', '2', '--set', 'alpha=0', '--out', {str(out)!r}])\n"
        "print('RESULT', rc, n['request'], n['hit'], n['miss'])\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, cwd=ROOT, timeout=600
    )
    assert r.returncode == 0, r.stderr[-2000:]
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT")][-1].split()
    return tuple(int(v) for v in line[1:])


def test_second_cli_simulate_loads_compiled_code_from_the_persistent_cache(tmp_path):
    cache = tmp_path / "cache"
    rc1, req1, hit1, miss1 = _cli(cache, tmp_path / "a.csv")
    assert rc1 == 0 and req1 > 0 and hit1 == 0 and miss1 == req1
    # the first run compiles and writes what it compiled to the persistent cache
    entries = sorted(p.name for p in cache.iterdir())
    assert entries
    rc2, req2, hit2, miss2 = _cli(cache, tmp_path / "b.csv")
    # the second run compiles nothing: every request is a hit (none holds a host
    # callback, which JAX would not cache: the CLI runs equinox's checks in "nan" mode)
    assert rc2 == 0 and req2 == req1 and hit2 == req2 and miss2 == 0
    assert sorted(p.name for p in cache.iterdir()) == entries  # nothing new written
