"""Batched simulation and batched fits sharded over several devices equal the
single-device batch, and the sweep runs a grid through it (issue 7 items 5, 6)."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import idm_jax as I
from idm_jax import waveforms as W

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

_SCRIPT = textwrap.dedent(
    """
    import json, sys
    import numpy as np, jax
    import idm_jax as I
    from idm_jax import waveforms as W
    ps = I.stack([I.IDM(I.IDMParams(alpha=0.0, sigma0=s)) for s in np.linspace(6e5, 1.4e6, 6)])
    ws = I.stack([W.superellipse(p=q, V_max=v) for q, v in zip([1., 2., 3., 1., 2., 3.],
                                                               [60., 80., 100., 100., 80., 60.])])
    tr = I.simulate_batch(ps, ws, 2, ts=np.linspace(0.0, 6e-3, 5))
    print(json.dumps({"n_dev": jax.device_count(),
                      "x1": np.asarray(tr.x1).tolist(), "h": np.asarray(tr.h).tolist(),
                      "steps": np.asarray(tr.num_steps).tolist(),
                      "sharding": str(I.batch_mesh().shape)}))
    """
)


def _run(n_devices):
    env = {
        **os.environ,
        "XLA_FLAGS": f"--xla_force_host_platform_device_count={n_devices}",
        "JAX_PLATFORMS": "cpu",
    }
    out = subprocess.run(
        [sys.executable, "-c", _SCRIPT],
        env=env,
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def runs():
    return _run(1), _run(4)


def test_batch_is_split_over_four_cpu_devices(runs):
    one, four = runs
    assert one["n_dev"] == 1 and four["n_dev"] == 4
    assert "4" in four["sharding"]


def test_sharded_batch_equals_single_device_batch(runs):
    # 6 lanes on 4 devices: padded to 8, each device runs its own step loop; the
    # trajectories are the same numbers as on one device (to round-off).
    one, four = runs
    np.testing.assert_allclose(four["x1"], one["x1"], rtol=0, atol=1e-15)
    np.testing.assert_allclose(four["h"], one["h"], rtol=0, atol=1e-15)
    assert np.all(np.asarray(one["x1"])[:, -1] > 0)  # every lane stepped forward


def test_batched_simulation_equals_a_loop_of_single_simulations():
    sig = [7e5, 1.3e6]
    cfg = I.TSIT5_SOLVER
    tr = I.simulate_batch(
        [I.IDMParams(alpha=0.0, sigma0=s) for s in sig], W.ellipse(), 2, config=cfg
    )
    loop = [
        float(I.simulate_final(I.IDMParams(alpha=0.0, sigma0=s), W.ellipse(), 2, config=cfg).x1[-1])
        for s in sig
    ]
    # vmapped lanes take their own steps; at Tsit5's 1e-8 they agree to ~pm
    np.testing.assert_allclose(np.asarray(tr.x1)[:, -1], loop, rtol=0, atol=2e-11)


_FIT_SCRIPT = textwrap.dedent(
    """
    import json
    import numpy as np, jax
    import idm_jax as I
    from idm_jax import synth
    from idm_jax.fit import fit_batch
    TRUE = I.IDMParams(alpha=0.5, beta=0.01, gamma=0.002)
    FREE = ("alpha", "beta")
    # 6 fixed-body recordings (1 ellipse cycle, 61 samples, 5 nm noise + 10 nm quantum)
    recs = [[synth.measure(I.FixedBody(TRUE), I.waveforms.ellipse(), 1, fs=20e3,
                           noise=5e-9, experiment="fixed_body", seed=s, name=f"r{s}.csv")]
            for s in range(6)]
    model = I.FixedBody(TRUE.replace(alpha=0.4, beta=0.012))
    one = fit_batch(model, recs, FREE, mesh=I.batch_mesh(jax.devices()[:1]))
    many = fit_batch(model, recs, FREE)  # default: every device (6 fits padded to 8)
    # new start values, same shapes: the sharded batch fit is not compiled again
    from idm_jax._sharding import _run_sharded
    size = lambda: _run_sharded._cached._cache_size()  # equinox's jit cache (its internals)
    n_cache = size()
    again = fit_batch(model, recs, FREE, starts=[{"alpha": 0.45, "beta": 0.011}] * 6)
    n_cache_again = size()
    # the mechanism: the fits' split puts 2 of 8 lanes on each of the 4 devices
    y = I.sharded_vmap(lambda v: v * 2.0, (np.arange(8.0),), manual=False)
    out = {"n_dev": jax.device_count(),
           "shard_rows": [int(s.data.shape[0]) for s in y.addressable_shards],
           "y": np.asarray(y).tolist(), "recompiled": n_cache_again - n_cache}
    for key, res in (("one", one), ("many", many), ("again", again)):
        out[key] = {"values": [[r.values[n] for n in FREE] for r in res],
                    "stderr": [[r.stderr[n] for n in FREE] for r in res],
                    "n_iter": [r.n_iter for r in res], "success": [r.success for r in res],
                    "rmse": [r.rmse_total for r in res]}
    print(json.dumps(out))
    """
)


@pytest.fixture(scope="module")
def fit_runs():
    env = {
        **os.environ,
        "XLA_FLAGS": "--xla_force_host_platform_device_count=4",
        "JAX_PLATFORMS": "cpu",
    }
    out = subprocess.run(
        [sys.executable, "-c", _FIT_SCRIPT],
        env=env,
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_batched_fits_are_split_over_four_cpu_devices(fit_runs):
    assert fit_runs["n_dev"] == 4
    assert fit_runs["shard_rows"] == [2, 2, 2, 2]
    assert fit_runs["y"] == [2.0 * i for i in range(8)]


def test_sharded_batch_fit_equals_single_device_batch_fit_and_recovers_truth(fit_runs):
    # 6 fits on 4 devices (padded to 8, padding dropped) give the same optima, standard
    # errors and iteration counts as the plain vmapped batch on one device
    one, many = fit_runs["one"], fit_runs["many"]
    assert len(many["values"]) == 6
    np.testing.assert_allclose(many["values"], one["values"], rtol=1e-10, atol=0)
    np.testing.assert_allclose(many["stderr"], one["stderr"], rtol=1e-8, atol=0)
    assert many["n_iter"] == one["n_iter"]
    assert all(many["success"])
    # every fit recovers the truth (alpha = 0.5, beta = 0.01) within its standard errors
    vals, se = np.asarray(many["values"]), np.asarray(many["stderr"])
    truth = np.array([0.5, 0.01])
    assert np.all(np.abs(vals - truth) < 4 * se), (vals, se)
    assert np.all(np.abs(vals - truth) < 0.05 * truth)
    # the fits differ (different noise draws): the batch did not copy one lane
    assert np.ptp(vals[:, 0]) > 0
    expected = np.sqrt(5e-9**2 + (10e-9) ** 2 / 12)
    assert np.all(np.asarray(many["rmse"]) < 1.3 * expected)


def test_sharded_batch_fit_compiles_once_per_shape(fit_runs):
    # a second sharded batch from other start values reuses the compiled fit and lands
    # on the same optima (to LM's tolerance)
    assert fit_runs["recompiled"] == 0
    np.testing.assert_allclose(fit_runs["again"]["values"], fit_runs["many"]["values"], rtol=1e-5)


def test_sweep_cli_writes_one_row_per_grid_point_with_step_per_cycle(tmp_path):
    grid = {
        "waveform": {
            "shape": "ellipse",
            "direction": "forward",
            "amplitude": 100,
            "period": 0.003,
            "rise": 0.0005,
        },
        "cycles": 2,
        "set": {"alpha": 0.0},
        "grid": {"amplitude": [60, 100], "p": [1, 2], "direction": ["forward", "backward"]},
    }
    gpath = tmp_path / "grid.json"
    gpath.write_text(json.dumps(grid))
    out = tmp_path / "results.csv"
    r = subprocess.run(
        [sys.executable, "-m", "idm_jax", "sweep", str(gpath), "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
        env={**os.environ, "IDM_JAX_CACHE_DIR": "off"},
    )
    assert r.returncode == 0, r.stderr[-2000:]
    import csv

    rows = list(csv.DictReader(open(out)))
    assert len(rows) == 8
    assert {"amplitude", "p", "direction", "step_per_cycle_um", "success"} <= set(rows[0])
    step = {
        (float(x["amplitude"]), float(x["p"]), x["direction"]): float(x["step_per_cycle_um"])
        for x in rows
    }
    for (a, p, d), s in step.items():
        assert (s > 0) == (d == "forward"), (a, p, d, s)  # backward drives step back
        if a == 60:
            assert abs(s) < abs(step[(100.0, p, d)])  # a larger amplitude steps further
    # a row equals the single simulation of its grid point, to 0.1 nm (the batch rounds
    # differently, and the default's 1e-6 tolerance carries that to ~0.02 nm)
    ref = I.simulate_final(I.IDMParams(alpha=0.0), W.superellipse(p=2.0, V_max=100.0), 2)
    assert step[(100.0, 2.0, "forward")] == pytest.approx(float(ref.x1[-1]) / 2 * 1e6, abs=1e-4)


def test_sweep_rejects_unknown_grid_keys_with_a_clear_message(tmp_path):
    gpath = tmp_path / "grid.json"
    gpath.write_text(json.dumps({"grid": {"sigma_0": [1e6]}}))
    r = subprocess.run(
        [sys.executable, "-m", "idm_jax", "sweep", str(gpath), "--out", str(tmp_path / "o.csv")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert r.returncode == 2
    assert "sigma_0" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o.csv").exists()
