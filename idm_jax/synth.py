"""Synthetic measurements through the paper's measurement chain (Section 4).

A simulated drive becomes a :class:`~idm_jax.io.Recording` as the rig would record it:
the command sampled at `fs` and quantised by the 12-bit DA converter over +-200 V (the
PE is driven by that staircase, linearly interpolated), the displacement with white
sensor noise, quantised to the sensor's 10 nm resolution and clipped to its +-25 um
range. Seeded: the same seed gives the same recording.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from . import waveforms as W
from ._model import IDM, FixedBody
from ._simulate import simulate, simulate_fixed_body
from .io import EXPERIMENTS, SENSOR_RANGE, V_LIMIT, Recording, SensorRangeWarning

DA_BITS = 12
SENSOR_QUANTUM = 10e-9


def quantize_command(V, bits: int = DA_BITS, v_range: float = V_LIMIT):
    """Round V [V] to the DA converter's grid: 2**bits levels over +-v_range."""
    lsb = 2 * v_range / 2**bits
    return np.clip(np.round(np.asarray(V) / lsb) * lsb, -v_range, v_range - lsb)


def quantize_sensor(x, quantum: float = SENSOR_QUANTUM):
    """Round x [m] to the sensor's resolution."""
    if quantum <= 0:
        return np.asarray(x)
    return np.round(np.asarray(x) / quantum) * quantum


def _check_measure_args(cycles, fs, noise, quantum, da_bits, experiment):
    """Clear errors for a measurement chain that cannot exist."""
    if isinstance(cycles, bool) or not isinstance(cycles, (int, np.integer)) or cycles < 1:
        raise ValueError(f"cycles must be a positive integer, got {cycles!r}")
    if not (isinstance(fs, (int, float, np.number)) and math.isfinite(fs) and fs > 0):
        raise ValueError(f"sampling rate fs = {fs!r} Hz must be a positive number")
    if not (math.isfinite(noise) and noise >= 0):
        raise ValueError(f"sensor noise = {noise!r} m must be >= 0 (a standard deviation)")
    if noise > 1e-6:
        raise ValueError(
            f"sensor noise = {noise!r} m is above 1 um: is it in metres? "
            f"(the paper's sensor resolves 10 nm)"
        )
    if not (math.isfinite(quantum) and quantum >= 0):
        raise ValueError(f"sensor quantum = {quantum!r} m must be >= 0 (0 disables it)")
    if da_bits is not None and (not isinstance(da_bits, (int, np.integer)) or da_bits < 1):
        raise ValueError(f"da_bits = {da_bits!r} must be a positive integer or None")
    if experiment not in EXPERIMENTS:
        raise ValueError(f"experiment {experiment!r} is unknown: use one of {EXPERIMENTS}")


def sensor(x, *, noise: float = 2e-9, quantum: float = SENSOR_QUANTUM, seed: int = 0):
    """The sensor's view of a clean displacement `x` [m]: white noise of std `noise`,
    the `quantum` resolution and the +-25 um range (seeded, reproducible). Lets many
    noise draws share one simulation."""
    rng = np.random.default_rng(seed)
    x = np.asarray(x, dtype=float) + noise * rng.standard_normal(np.shape(x))
    return np.clip(quantize_sensor(x, quantum), -SENSOR_RANGE, SENSOR_RANGE)


def drive_dict(waveform: W.Superellipse, cycles: int) -> dict:
    """The ``drive`` object (docs/data-formats.md) of a superellipse waveform."""
    p = float(waveform.p)
    shape = "ellipse" if p == 2.0 else "triangle" if p == 1.0 else "superellipse"
    d = {
        "shape": shape,
        "direction": waveform.direction,
        "V_max": float(waveform.V_max),
        "T": float(waveform.T),
        "t_r": float(waveform.t_r),
        "cycles": int(cycles),
    }
    if shape == "superellipse":
        d["p"] = p
    return d


def measure(
    model,
    waveform,
    cycles: int,
    *,
    fs: float = 100e3,
    noise: float = 2e-9,
    quantum: float = SENSOR_QUANTUM,
    da_bits: int | None = DA_BITS,
    experiment: str = "stepping",
    seed: int = 0,
    name: str = "recording.csv",
    config=None,
    drive_pe_with_samples: bool = False,
) -> Recording:
    """Simulate `model` under `waveform` and record it through the measurement chain.

    **Arguments:** `model` (IDMParams / IDM / FixedBody), `waveform`, `cycles`; `fs`
    sampling rate [Hz]; `noise` sensor noise std [m]; `quantum` sensor resolution [m]
    (0 to disable); `da_bits` DA resolution (None = ideal command); `experiment`
    ``"stepping"`` (x = sensor reading of x1) or ``"fixed_body"`` (x = x_p).

    The PE is driven by the analytic waveform (what the recording's ``drive`` object
    describes), and the ``V`` column holds the quantised command samples. With
    ``drive_pe_with_samples=True`` the PE sees the quantised samples instead, linearly
    interpolated (a DA converter with a reconstruction filter) — at 100 kHz this
    rounds off the ellipse's steep end and changes the step by several percent.
    """
    _check_measure_args(cycles, fs, noise, quantum, da_bits, experiment)
    rng = np.random.default_rng(seed)
    duration = float(waveform.duration(cycles))
    n = int(np.floor(duration * fs + 1e-9)) + 1
    t = np.arange(n) / fs
    V_cmd = np.asarray(waveform.voltage(t))
    if da_bits is not None:
        V_cmd = quantize_command(V_cmd, da_bits)
    if drive_pe_with_samples:
        drive, sim_cycles = W.sampled(t, V_cmd), 1
    else:
        drive, sim_cycles = waveform, cycles
    kw = {} if config is None else {"config": config}
    if experiment == "fixed_body":
        rig = FixedBody(model.params, model.effects) if isinstance(model, IDM) else model
        tr = simulate_fixed_body(rig, drive, sim_cycles, ts=t, **kw)
        x = np.asarray(tr.xp if tr.x is None else tr.x)  # the sensor's reading of x_p
    else:
        tr = simulate(model, drive, sim_cycles, ts=t, **kw)
        x = np.asarray(tr.x)
    x = x + noise * rng.standard_normal(x.shape)
    out = np.abs(x) > SENSOR_RANGE
    if out.any():
        idx = np.flatnonzero(out)
        warnings.warn(
            f"{name}: {idx.size} sample(s) leave the sensor's +-25 um range (samples "
            f"{idx[0]}..{idx[-1]}, t = {t[idx[0]]:.6g}..{t[idx[-1]]:.6g} s) and are clipped "
            f"as the real sensor would; lower V_max or the number of cycles",
            SensorRangeWarning,
            stacklevel=2,
        )
    x = np.clip(quantize_sensor(x, quantum), -SENSOR_RANGE, SENSOR_RANGE)
    d = drive_dict(waveform, cycles) if isinstance(waveform, W.Superellipse) else None
    return Recording(
        t=t,
        V=V_cmd,
        x=x,
        name=name,
        experiment=experiment,
        drive=d,
        comments=[
            f"synthetic: idm_jax.synth.measure, fs={fs:g} Hz, noise={noise:g} m, "
            f"quantum={quantum:g} m, DA bits={da_bits}, seed={seed}"
        ],
    )
