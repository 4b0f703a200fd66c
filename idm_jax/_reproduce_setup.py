"""The set-up of the reproduction of Section 6 (:mod:`idm_jax.reproduce`): the paper's
numbers, its four drives, the scaled Bouc-Wen parameters, the step-per-cycle measure
and :class:`Reproduction`, the record of a run."""

from __future__ import annotations

import dataclasses

import numpy as np

from . import waveforms
from ._params import LITERAL_BOUC_WEN, IDMParams
from ._simulate import Trajectory

PAPER_LOSS_PERCENT = 9.4
PAPER_COMPENSATED_LOSS_PERCENT = 0.15
WAVEFORM_KEYS = ("ellipse_forward", "triangle_forward", "ellipse_backward", "triangle_backward")


def drive(key: str, **kw) -> waveforms.Superellipse:
    """The paper's drive for a key such as ``"ellipse_forward"`` (100 V, 3 ms, 0.5 ms)."""
    shape, direction = key.split("_")
    return {"ellipse": waveforms.ellipse, "triangle": waveforms.triangle}[shape](
        direction=direction, **kw
    )


def bouc_wen_scaled(scale: float, base: IDMParams | None = None) -> IDMParams:
    """Parameters with `(alpha, beta, gamma) = scale * (10, 0.06, -0.06)`."""
    base = IDMParams() if base is None else base
    return base.replace(**{k: scale * v for k, v in LITERAL_BOUC_WEN.items()})


def step_per_cycle(traj: Trajectory, cycles: int, last: int | None = None) -> float:
    """Mean advance of x1 per period over the `last` cycles (default: last half) [m]."""
    last = max(1, cycles // 2) if last is None else last
    t, x1 = np.asarray(traj.t), np.asarray(traj.x1)
    T = (t[-1] - t[0]) / cycles
    x_end = np.interp(t[-1], t, x1)
    x_start = np.interp(t[-1] - last * T, t, x1)
    return float((x_end - x_start) / last)


@dataclasses.dataclass
class Reproduction:
    """Numbers (``summary``, the reproduction.json content) and the trajectories behind them."""

    summary: dict
    trajectories: dict  # (label, waveform key) -> Trajectory
    params: dict  # label -> IDMParams ("none", "chosen", "literal")
    cycles: int
