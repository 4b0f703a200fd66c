"""Memory independent of the number of cycles when only the final state is saved
(issue 7 items 4 and 6): no full history is kept."""

import os
import subprocess
import sys
import textwrap

import pytest

import idm_jax as I
from idm_jax import waveforms as W
from idm_jax._model import IDM
from idm_jax._simulate import _simulate_final_jit, resolve_adjoint, step_budget

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _compiled_bytes(cycles):
    w, cfg = W.ellipse(), resolve_adjoint(I.FAST_SOLVER)
    low = _simulate_final_jit.lower(
        IDM(I.IDMParams(alpha=0.0)), w, cycles, None, cfg, step_budget(w, cycles, cfg)
    )
    m = low.compile().memory_analysis()
    return m.temp_size_in_bytes + m.output_size_in_bytes + m.argument_size_in_bytes


def test_final_state_solve_buffers_do_not_grow_with_cycles():
    # XLA's own buffer assignment for the compiled solve: 10 and 10 000 cycles differ
    # only by the corner table (2 per cycle, 8 bytes each), not by a step history
    # (~6e6 steps x 6 states x 8 bytes = 300 MB at 10 000 cycles).
    small, big = _compiled_bytes(10), _compiled_bytes(10_000)
    corners = (2 * 10_000 + 1) * 8
    assert big - small < 4 * corners + 64_000, (small, big)


_SCRIPT = textwrap.dedent(
    """
    import resource, time, sys
    import idm_jax as I
    from idm_jax import waveforms as W
    p = I.IDMParams(alpha=0.0)
    tr = I.simulate_final(p, W.ellipse(), 10, config=I.FAST_SOLVER)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    s10 = int(tr.num_steps)
    t0 = time.perf_counter()
    tr = I.simulate_final(p, W.ellipse(), 10_000, config=I.FAST_SOLVER)
    el = time.perf_counter() - t0
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print("RESULT", float(tr.x1[-1]), int(tr.num_steps), s10, rss0, rss1, el)
    """
)


@pytest.mark.slow
@pytest.mark.long  # ~1-2 min: run with IDM_LONG_TESTS=1; the buffer-size test above runs always
def test_ten_thousand_cycle_final_state_solve_runs_in_bounded_memory():
    r = subprocess.run(
        [sys.executable, "-c", _SCRIPT], capture_output=True, text=True, cwd=ROOT, timeout=1200
    )
    assert r.returncode == 0, r.stderr[-2000:]
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT")][-1].split()
    x1, steps, s10, rss0, rss1 = (
        float(line[1]),
        int(line[2]),
        int(line[3]),
        int(line[4]),
        int(line[5]),
    )
    # the drive keeps stepping: ~0.42 um per cycle forward (ellipse, no hysteresis)
    assert 0.35e-6 * 10_000 < x1 < 0.5e-6 * 10_000
    # cost linear in cycles: steps per cycle as in a 10-cycle run (to 10 %)
    assert abs(steps / 10_000 - s10 / 10) < 0.1 * s10 / 10
    # peak memory (ru_maxrss, kB) grew by less than 100 MB; a history would be ~300 MB
    assert rss1 - rss0 < 100_000, (rss0, rss1)
