r"""Cases with missing physics concealed in them: the proof of :mod:`idm_jax.diagnose`.

:func:`make_case` simulates a device (the paper's model with varied parameters, plus
zero, one or two effects of :mod:`idm_jax.effects`, or an effect outside the library)
through the measurement chain of :func:`idm_jax.synth.measure` (sensor noise, 10 nm
quantisation, 12-bit command) and writes a case (docs/data-formats.md). What was concealed is *not*
written into the case folder: :func:`make_case` returns it (and :func:`make_suite`
writes it to a separate ``truth.json``), so a diagnosis of the folder is blind.

Strengths, device parameters, noise and seeds are drawn at random from ranges
(:data:`STRENGTHS`), so nothing is tuned to one case. Two sizes of recording plan:
``"full"`` (five recordings, 10-12 cycles at 50 kHz: what the detection table uses) and
``"short"`` (three recordings, 3 cycles at 25 kHz: what the blind tests use).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import ClassVar

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import effects as E, waveforms as W
from ._model import IDM, AbstractEffect, FixedBody
from ._params import IDMParams
from .io import write_case
from .synth import measure


class QuadraticDrag(AbstractEffect):
    r"""An effect *outside* the library: aerodynamic/viscous drag quadratic in velocity,
    $F_1 = -c_d\, v_1 |v_1|$ (`c_d` [N s^2/m^2]). Used for the out-of-library case."""

    c_d: Float[Array, ""]
    name: ClassVar[str] = "quadratic_drag"

    def __init__(self, c_d=0.0):
        self.c_d = jnp.asarray(c_d, dtype=float)

    def forces(self, t, y, ye, V, params):
        return -self.c_d * y[1] * jnp.abs(y[1]), 0.0


def _loguniform(rng, lo, hi):
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def _signed(rng, lo, hi):
    return float(rng.choice([-1.0, 1.0]) * rng.uniform(lo, hi))


#: effect name -> function(rng) -> effect instance with a random strength
STRENGTHS = {
    "amplifier_bandwidth": lambda r: E.AmplifierBandwidth(
        tau=1.0 / (2 * np.pi * _loguniform(r, 1.5e3, 5e3))
    ),
    "piezo_creep": lambda r: E.PiezoCreep(
        k_c=r.uniform(0.03, 0.08), tau_c=_loguniform(r, 3e-3, 2e-2)
    ),
    "external_force": lambda r: E.ExternalForce(F_ext=_signed(r, 0.04, 0.12)),
    "preload_spring": lambda r: E.PreloadSpring(k_s=_loguniform(r, 2e4, 6e4)),
    "friction_position_dependence": lambda r: E.FrictionPositionDependence(
        a1=_signed(r, 0.5, 1.0), a2=r.uniform(-0.3, 0.3)
    ),
    "normal_force_modulation": lambda r: E.NormalForceModulation(kappa=_signed(r, 0.05, 0.15)),
    "mount_compliance": lambda r: E.MountCompliance(
        C=_loguniform(r, 1e-7, 4e-7), m_t=_loguniform(r, 0.1, 0.4), zeta=r.uniform(0.05, 0.2)
    ),
    "rate_dependent_hysteresis": lambda r: E.RateDependentHysteresis(k_r=r.uniform(0.4, 1.0)),
    "sensor_lowpass": lambda r: E.SensorLowpass(tau=1.0 / (2 * np.pi * _loguniform(r, 1.5e3, 5e3))),
    "sensor_gain": lambda r: E.SensorGain(g=_signed(r, 0.02, 0.05), c2=r.uniform(-0.02, 0.02)),
    "quadratic_drag": lambda r: QuadraticDrag(c_d=_loguniform(r, 2e3, 5e3)),
}


def random_device(rng) -> dict[str, float]:
    """Device parameters that differ from the defaults (what the baseline fit must find)."""
    mu_s = rng.uniform(0.5, 0.6)
    return {
        "d33": 1.24e-7 * rng.uniform(0.95, 1.05),
        "alpha": rng.uniform(0.2, 0.5),
        # the saturating loop of the paper's beta, gamma (the diagnosis suite is
        # calibrated on it)
        "beta": 0.06,
        "gamma": -0.06,
        "mu_s": mu_s,
        "mu_k": mu_s * rng.uniform(0.78, 0.86),
        "sigma0": _loguniform(rng, 7e5, 1.5e6),
    }


def recording_plan(size: str = "full"):
    """[(name, waveform, cycles, experiment)] of the recordings of a case."""
    if size == "full":
        return [
            ("fwd_ellipse_100V_333Hz.csv", W.ellipse("forward", 100.0), 12, "stepping"),
            ("bwd_ellipse_100V_333Hz.csv", W.ellipse("backward", 100.0), 12, "stepping"),
            (
                "fwd_ellipse_70V_500Hz.csv",
                W.ellipse("forward", 70.0, T=2e-3, t_r=3.3e-4),
                12,
                "stepping",
            ),
            ("fwd_triangle_100V_333Hz.csv", W.triangle("forward", 100.0), 10, "stepping"),
            ("fixed_ellipse_100V_333Hz.csv", W.ellipse("forward", 100.0), 4, "fixed_body"),
        ]
    if size == "short":
        return [
            ("fwd_ellipse_100V.csv", W.ellipse("forward", 100.0), 3, "stepping"),
            ("bwd_ellipse_100V.csv", W.ellipse("backward", 100.0), 3, "stepping"),
            ("fixed_ellipse_100V.csv", W.ellipse("forward", 100.0), 2, "fixed_body"),
        ]
    raise ValueError(f"size must be 'full' or 'short', got {size!r}")


def make_case(
    out,
    effects=(),
    *,
    device=None,
    size="full",
    noise=None,
    fs=None,
    seed=0,
    overwrite=False,
    known=None,
):
    """Simulate a device with `effects` concealed and write it as a case (docs/data-formats.md).

    **Arguments:** `out` case folder; `effects` effect instances (or vocabulary names,
    drawn at a random strength); `device` parameter overrides (default: drawn at random);
    `size` ``"full"``/``"short"``; `noise` sensor noise std [m] (default 2-3 nm at random);
    `fs` [Hz] (50 kHz full, 25 kHz short); `known` the parameters written into
    case.json as known (default: the masses).

    **Returns:** the truth as a dict (effects with parameters, device, noise) — not
    written into the case folder.
    """
    rng = np.random.default_rng(seed)
    effects = [STRENGTHS[e](rng) if isinstance(e, str) else e for e in effects]
    device = random_device(rng) if device is None else dict(device)
    noise = float(rng.uniform(2e-9, 3e-9)) if noise is None else float(noise)
    fs = (50e3 if size == "full" else 25e3) if fs is None else float(fs)
    params = IDMParams(**device)
    model = IDM(params, effects)
    recs = []
    for k, (name, w, cycles, exp) in enumerate(recording_plan(size)):
        m = model if exp == "stepping" else FixedBody(params, effects)
        recs.append(
            measure(
                m,
                w,
                cycles,
                fs=fs,
                noise=noise,
                experiment=exp,
                seed=int(rng.integers(2**31)) + k,
                name=name,
            )
        )
    for r in recs:  # nothing in the file says what was simulated
        r.comments = ["synthetic recording (idm_jax.synth_cases)"]
    known = {"m1": 0.17575, "m2": 0.015} if known is None else known
    write_case(out, recs, description="IDM recordings", parameters=known, overwrite=overwrite)
    quantum_noise = np.sqrt(noise**2 + (10e-9) ** 2 / 12)
    return {
        "effects": [{"effect": e.name, "params": _effect_params(e)} for e in effects],
        "device": device,
        "noise": noise,
        "noise_floor": float(quantum_noise),
        "fs": fs,
        "size": size,
        "seed": seed,
    }


def _effect_params(e) -> dict[str, float]:
    return {k: float(v) for k, v in e.report().items()}


#: the cases of a suite: name -> list of effects (names)
SUITE = {
    "control": [],
    **{name: [name] for name in E.VOCABULARY},
    "out_of_library": ["quadratic_drag"],
}
PAIRS = {
    "pair_external_force+sensor_lowpass": ["external_force", "sensor_lowpass"],
    "pair_amplifier_bandwidth+preload_spring": ["amplifier_bandwidth", "preload_spring"],
}


def make_suite(out, *, size="full", seed=0, cases=None, pairs=False, overwrite=False):
    """Write every case of :data:`SUITE` (and :data:`PAIRS`) under `out`, with the truth
    in ``out/truth.json`` (outside every case folder). Returns the truth dict."""
    out = Path(out)
    todo = dict(SUITE, **(PAIRS if pairs else {}))
    if cases is not None:
        todo = {k: v for k, v in todo.items() if k in cases}
    truth = {}
    for i, (name, effs) in enumerate(todo.items()):
        truth[name] = make_case(
            out / name, effs, size=size, seed=seed * 1000 + i, overwrite=overwrite
        )
    (out / "truth.json").write_text(json.dumps(truth, indent=2) + "\n")
    return truth


__all__ = [
    "QuadraticDrag",
    "STRENGTHS",
    "SUITE",
    "PAIRS",
    "make_case",
    "make_suite",
    "random_device",
    "recording_plan",
]
