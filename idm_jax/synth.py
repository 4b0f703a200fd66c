"""Synthetic measurements through the paper's measurement chain (Section 4).

A simulated drive becomes a :class:`~idm_jax.io.Recording` as the rig would record it:
the command sampled at `fs` and quantised by the 12-bit DA converter over +-200 V (the
PE is driven by that staircase, linearly interpolated), the displacement with white
sensor noise, quantised to the sensor's 10 nm resolution and clipped to its +-25 um
range. Seeded: the same seed gives the same recording.
"""

from __future__ import annotations

import numpy as np

from . import waveforms as W
from ._model import IDM, FixedBody
from ._simulate import simulate, simulate_fixed_body
from .io import SENSOR_RANGE, V_LIMIT, Recording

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


def drive_dict(waveform: W.Superellipse, cycles: int) -> dict:
    """The DATA.md ``drive`` object of a superellipse waveform."""
    p = float(waveform.p)
    shape = "ellipse" if p == 2.0 else "triangle" if p == 1.0 else "superellipse"
    d = {"shape": shape, "direction": waveform.direction, "V_max": float(waveform.V_max),
         "T": float(waveform.T), "t_r": float(waveform.t_r), "cycles": int(cycles)}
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
        tr = simulate_fixed_body(model if not isinstance(model, IDM) else FixedBody(model.params),
                                 drive, sim_cycles, ts=t, **kw)
        x = np.asarray(tr.xp)
    else:
        tr = simulate(model, drive, sim_cycles, ts=t, **kw)
        x = np.asarray(tr.x)
    x = x + noise * rng.standard_normal(x.shape)
    x = np.clip(quantize_sensor(x, quantum), -SENSOR_RANGE, SENSOR_RANGE)
    d = drive_dict(waveform, cycles) if isinstance(waveform, W.Superellipse) else None
    return Recording(
        t=t, V=V_cmd, x=x, name=name, experiment=experiment, drive=d,
        comments=[f"synthetic: idm_jax.synth.measure, fs={fs:g} Hz, noise={noise:g} m, "
                  f"quantum={quantum:g} m, DA bits={da_bits}, seed={seed}"],
    )
