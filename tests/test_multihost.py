"""The multi-host path, run: two JAX processes on this machine (a localhost coordinator,
``jax.distributed`` over gloo, two CPU devices each) split one ``idm sweep --distributed``
between them, and its CSV equals the single-process, single-device sweep's (issue "Fast
by default", item: the multi-host path actually run).

Each process is started as a user would start it on a host of a cluster: the same
command, ``JAX_COORDINATOR_ADDRESS``, ``JAX_NUM_PROCESSES`` and ``JAX_PROCESS_ID`` set
(read by ``idm_jax.initialize_distributed``), ``XLA_FLAGS`` giving the host's devices.
"""

import csv
import json
import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TIMEOUT_S = 300

# 6 grid points on 2 x 2 = 4 devices: padded to 8, each device runs 2 lanes, and the
# lanes of one device are not those of the other process
GRID = {
    "waveform": {"shape": "ellipse", "direction": "forward", "period": 0.003, "rise": 0.0005},
    "cycles": 2,
    "set": {"alpha": 0.0},
    "grid": {"amplitude": [80, 100], "sigma0": [6e5, 1e6, 1.4e6]},
}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _start(args, n_local_devices, extra_env=None):
    env = {
        **os.environ,
        "XLA_FLAGS": f"--xla_force_host_platform_device_count={n_local_devices}",
        "JAX_PLATFORMS": "cpu",
        "IDM_JAX_CACHE_DIR": "off",
        **(extra_env or {}),
    }
    return subprocess.Popen(
        [sys.executable, "-m", "idm_jax", "sweep", *map(str, args)],
        env=env,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_all(procs):
    """Wait for every process; if one fails, the others (waiting on it) are stopped."""
    deadline = time.monotonic() + TIMEOUT_S
    try:
        while any(p.poll() is None for p in procs):
            if any(p.returncode not in (None, 0) for p in procs) or time.monotonic() > deadline:
                break
            time.sleep(0.2)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    outs = [p.communicate(timeout=30) for p in procs]
    for p, (_, err) in zip(procs, outs):
        assert p.returncode == 0, f"rc {p.returncode} (timeout {TIMEOUT_S} s):\n{err[-3000:]}"
    return outs


def _read(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("multihost")
    grid = d / "grid.json"
    grid.write_text(json.dumps(GRID))
    port = _free_port()
    cluster = {"JAX_COORDINATOR_ADDRESS": f"127.0.0.1:{port}", "JAX_NUM_PROCESSES": "2"}
    procs = [_start([grid, "--out", d / "one.csv"], 1)] + [
        _start(
            [grid, "--out", d / f"multi{i}.csv", "--distributed"],
            2,
            {**cluster, "JAX_PROCESS_ID": str(i)},
        )
        for i in range(2)
    ]
    outs = _wait_all(procs)
    return d, [o for o, _ in outs]


def test_two_processes_share_one_sweep(runs):
    d, stdout = runs
    # the batch ran on the 4 devices of both processes; process 0 alone wrote the CSV
    assert "on 4 device(s)" in stdout[1]
    assert "on 1 device(s)" in stdout[0]
    assert (d / "multi0.csv").is_file()
    assert not (d / "multi1.csv").exists()
    assert "wrote" not in stdout[2] and "simulating" not in stdout[2]


def test_multihost_sweep_equals_the_single_process_sweep(runs):
    d, _ = runs
    one, multi = _read(d / "one.csv"), _read(d / "multi0.csv")
    assert len(one) == len(multi) == 6
    assert [r.keys() for r in one] == [r.keys() for r in multi]
    for a, b in zip(one, multi):
        assert a["amplitude"] == b["amplitude"] and a["sigma0"] == b["sigma0"]
        assert a["success"] == b["success"] == "true"
        # the same solver and tolerance: a lane batched with others on another device
        # rounds differently, and the stick-slip's adaptive steps follow the rounding
        # (644 against 715 steps seen), while the results below agree to ~0.01 nm; a
        # tolerance 10x tighter would take ~1.6x the steps (fifth order: tol^(-1/5))
        assert abs(int(a["num_steps"]) - int(b["num_steps"])) <= 0.25 * int(a["num_steps"])
        for k in ("step_per_cycle_um", "net_displacement_um", "h_final_um"):
            np.testing.assert_allclose(float(b[k]), float(a[k]), rtol=0, atol=1e-4, err_msg=k)
        # the mean velocity over the 6 ms run: 0.1 nm of displacement is 1.7e-5 mm/s
        v = float(a["velocity_mm_per_s"])
        np.testing.assert_allclose(float(b["velocity_mm_per_s"]), v, rtol=0, atol=2e-5)
    steps = [float(r["step_per_cycle_um"]) for r in one]
    assert len(set(steps)) == 6 and min(steps) > 0  # distinct lanes, all stepping forward
