r"""Cases with physics *outside* the effects library concealed in them.

The proof of :func:`idm_jax.neural.close_gap`: three mechanisms that no effect of
:mod:`idm_jax.effects` models, each with a known kind of dependence:

- ``quadratic_drag``: $F_1 = -c_d v_1 \lvert v_1\rvert$ on the main body
  (``idm_jax.synth_cases.QuadraticDrag``); the description must name a dependence on
  velocity;
- ``d33_drift``: the stack warms up, $d_{33}(t) = d_{33}(1 + \kappa t)$; a slow
  drift in time;
- ``mount_backlash``: play of half-width $b$ in the PE-weight link, which transmits
  $k_p(\delta - b\tanh(\delta/b))$ instead of $k_p\delta$; a dependence on position
  (the PE's compression $\delta$).

:func:`make_unmodelled_case` writes a case (docs/data-formats.md; the truth is returned,
never written into the case folder) with stepping recordings; the **last recording is the held-out
one** (a drive at another amplitude), which the neural fit never sees.
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .. import waveforms as W
from .._model import IDM, AbstractEffect
from .._params import IDMParams
from ..io import write_case
from ..synth import SENSOR_QUANTUM, measure
from ..synth_cases import QuadraticDrag, random_device


class D33Drift(AbstractEffect):
    r"""A slow drift of the piezo coefficient, $d_{33}(t) = d_{33}(1 + \kappa t)$
    (`kappa` [1/s]; a stack warming up under drive). Acts in both experiments."""

    kappa: Float[Array, ""]
    name: ClassVar[str] = "d33_drift"
    acts_on_fixed_body: ClassVar[bool] = True

    def __init__(self, kappa=0.0):
        self.kappa = jnp.asarray(kappa, dtype=float)

    def stroke(self, t, ye, V, params):
        return self.kappa * t * params.d33 * V

    def report(self) -> dict[str, float]:
        return {"kappa": float(self.kappa)}


class MountBacklash(AbstractEffect):
    r"""Play of half-width `b` [m] where the weight is mounted on the PE: the link
    transmits $k_p(\delta - b\tanh(\delta/b))$ (a smoothed dead zone) instead of
    $k_p\delta$, $\delta = d_{33}V - h - (x_1 - x_2)$ the PE's compression."""

    b: Float[Array, ""]
    name: ClassVar[str] = "mount_backlash"

    def __init__(self, b=0.0):
        self.b = jnp.asarray(b, dtype=float)

    def forces(self, t, y, ye, V, params):
        delta = params.d33 * V - y[4] - (y[0] - y[2])
        b = jnp.maximum(self.b, 1e-12)
        F = params.k_p * self.b * jnp.tanh(delta / b)  # what the dead zone withholds
        return -F, F

    def report(self) -> dict[str, float]:
        return {"b": float(self.b)}


def _loguniform(rng, lo, hi):
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


#: out-of-library effect -> (function(rng) -> effect at a random strength, dependence)
UNMODELLED = {
    "quadratic_drag": (lambda r: QuadraticDrag(c_d=_loguniform(r, 1e4, 3e4)), "velocity"),
    # kappa [1/s] is drawn per case as a 10-20 % change of d33 over the recording
    "d33_drift": (lambda r, dur=9e-3: D33Drift(kappa=r.uniform(0.1, 0.2) / dur), "time_drift"),
    "mount_backlash": (lambda r: MountBacklash(b=_loguniform(r, 3e-9, 6e-9)), "position"),
}


def unmodelled_plan(size: str = "short"):
    """[(name, waveform, cycles)] of a case's stepping recordings; the last is held out."""
    if size == "short":
        return [
            ("fwd_ellipse_100V.csv", W.ellipse("forward", 100.0), 3),
            ("fwd_ellipse_70V.csv", W.ellipse("forward", 70.0), 3),
            ("fwd_ellipse_85V_heldout.csv", W.ellipse("forward", 85.0), 3),
        ]
    if size == "full":
        return [
            ("fwd_ellipse_100V.csv", W.ellipse("forward", 100.0), 8),
            ("bwd_ellipse_100V.csv", W.ellipse("backward", 100.0), 8),
            ("fwd_ellipse_70V_500Hz.csv", W.ellipse("forward", 70.0, T=2e-3, t_r=3.3e-4), 8),
            ("fwd_ellipse_85V_heldout.csv", W.ellipse("forward", 85.0), 8),
        ]
    raise ValueError(f"size must be 'short' or 'full', got {size!r}")


def make_unmodelled_case(
    out,
    effect: str | AbstractEffect,
    *,
    size: str = "short",
    device=None,
    noise=None,
    fs=None,
    seed=0,
    overwrite=False,
):
    """Write a case (docs/data-formats.md) with an out-of-library `effect` concealed in it.

    **Arguments:** `out` case folder; `effect` a name of :data:`UNMODELLED` (drawn at a
    random strength) or an effect instance; `size` ``"short"`` (3 recordings, 3 cycles,
    25 kHz: the blind tests) or ``"full"`` (4 recordings, 8 cycles, 50 kHz: the script);
    `device` parameter overrides (default drawn at random, as the library's cases);
    `noise` sensor noise std [m] (default 2-3 nm at random).

    **Returns:** the truth (effect, parameters, expected dependence, noise floor); it is
    not written into the case folder. The last recording is the held-out one.
    """
    rng = np.random.default_rng(seed)
    if isinstance(effect, str):
        if effect not in UNMODELLED:
            raise ValueError(
                f"unknown out-of-library effect {effect!r}: use one of "
                f"{', '.join(UNMODELLED)} or pass an effect instance"
            )
        make, dependence = UNMODELLED[effect]
        if effect == "d33_drift":
            dur = max(float(w.duration(c)) for _, w, c in unmodelled_plan(size))
            eff = make(rng, dur)
        else:
            eff = make(rng)
    else:
        eff, dependence = effect, None
    device = random_device(rng) if device is None else dict(device)
    noise = float(rng.uniform(2e-9, 3e-9)) if noise is None else float(noise)
    fs = (50e3 if size == "full" else 25e3) if fs is None else float(fs)
    model = IDM(IDMParams(**device), [eff])
    recs = []
    for k, (name, w, cycles) in enumerate(unmodelled_plan(size)):
        r = measure(
            model, w, cycles, fs=fs, noise=noise, seed=int(rng.integers(2**31)) + k, name=name
        )
        r.comments = ["synthetic recording (idm_jax.neural)"]
        recs.append(r)
    write_case(
        out,
        recs,
        description="IDM recordings (the last one is held out)",
        parameters={"m1": 0.17575, "m2": 0.015},
        overwrite=overwrite,
    )
    params = eff.report()
    return {
        "effect": eff.name,
        "params": params,
        "dependence": dependence,
        "device": device,
        "noise": noise,
        "noise_floor": float(np.sqrt(noise**2 + SENSOR_QUANTUM**2 / 12)),
        "fs": fs,
        "size": size,
        "seed": seed,
        "heldout": recs[-1].name,
    }
