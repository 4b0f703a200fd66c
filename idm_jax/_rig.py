"""Which form of the fixed-body rig a recording needs: eq. (6) or its quasi-static limit."""

from __future__ import annotations

import math

import numpy as np

from ._params import IDMParams

#: The quasi-static form is used when the PE's mode lies at least this factor above the
#: drive's bandwidth: the inertial error of $x_p$ is then of order
#: $(f/f_p)^2 \le 10^{-4}$ of the stroke (4 nm of a 40 um stroke).
QUASI_STATIC_RATIO = 100.0


def pe_resonance(params: IDMParams) -> float:
    r"""The fixed-body rig's undamped mode $f_p = \sqrt{k_p/m_p}/2\pi$ [Hz]."""
    return math.sqrt(float(params.k_p) / float(params.m_p)) / (2 * math.pi)


def drive_bandwidth(t, V) -> float:
    r"""The drive's bandwidth [Hz]: $|\dot V|_{99\%} / (\pi\,\mathrm{ptp}(V))$.

    For a sine of frequency f this is f; for a ramp of rise time $t_r$ it is
    $1/\pi t_r$. The 99th percentile of the sampled slope ignores a single jump (a
    drive switched on mid-cycle). Zero for a constant V.
    """
    t, V = np.asarray(t, float), np.asarray(V, float)
    span = float(np.ptp(V))
    if t.size < 3 or span == 0.0:
        return 0.0
    slope = np.abs(np.diff(V) / np.diff(t))
    return float(np.percentile(slope, 99.0)) / (math.pi * span)


def rig_form(recording, params: IDMParams | None = None) -> str:
    """``"quasi_static"`` or ``"dynamic"``: how a fixed-body `recording` is simulated.

    The recording's own :attr:`~idm_jax.io.Recording.rig` if it is not ``"auto"``;
    else quasi-static when :func:`pe_resonance` is at least
    :data:`QUASI_STATIC_RATIO` times :func:`drive_bandwidth` (a 1 Hz drive of the
    paper's PE: 6 kHz / 1 Hz; its 333 Hz drive stays dynamic). Stepping runs are
    always dynamic.
    """
    if recording.experiment != "fixed_body":
        return "dynamic"
    if recording.rig != "auto":
        return recording.rig
    p = IDMParams() if params is None else params
    f = drive_bandwidth(recording.t, recording.V)
    return "quasi_static" if pe_resonance(p) >= QUASI_STATIC_RATIO * f else "dynamic"
