"""x1 after 10 cycles against an independent scipy integration of the model's equations
(docs/model.md)
(tests/reference.py: numpy right-hand side, per-segment solves, the quarter ellipse in
an angle variable) to within 1 nm.

The fast cases use scipy's DOP853 at rtol = 1e-11 (about 4 s per 10 cycles; it agrees
with Radau to ~1e-5 nm); the @slow ones add the other cases and the implicit Radau
reference (~60 s on an idle 2-core machine). Measured: |x1 - x1_ref| <= 0.006 nm with
the chosen Bouc-Wen values, 0.06 nm with the literal ones (114 um of travel).
"""

from __future__ import annotations

import numpy as np
import pytest
import reference

import idm_jax as I
from idm_jax import waveforms as W

CYCLES = 10
HYSTERESIS = {
    "off": dict(alpha=0.0, beta=0.0, gamma=0.0),
    # the Bouc-Wen values `idm reproduce` chooses (9.4 % displacement loss)
    "on": dict(alpha=0.0625, beta=3.75e-4, gamma=-3.75e-4),
    # the paper's literal values (the body runs backwards ~14 um/cycle)
    "literal": dict(alpha=10.0, beta=0.06, gamma=-0.06),
}


def _jax_x1(shape, direction, bw):
    w = {"ellipse": W.ellipse, "triangle": W.triangle}[shape](direction=direction)
    tr = I.simulate(I.IDMParams(**bw), w, CYCLES, n_per_cycle=1)
    assert tr.x1.shape == (CYCLES + 1,)
    return np.asarray(tr.x1)


def _check(shape, direction, hyst, method):
    bw = HYSTERESIS[hyst]
    _, y = reference.integrate(shape, direction, cycles=CYCLES, method=method, **bw)
    x_ref = y[:, 0]
    x = _jax_x1(shape, direction, bw)
    # the body has really moved: > 1 um after 10 cycles
    assert abs(x_ref[-1]) > 1e-6
    # 1 nm at every period boundary, in particular after 10 cycles
    np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-9)


FAST = [
    ("ellipse", "forward", "on"),
    ("triangle", "backward", "on"),
]
SLOW = [
    ("ellipse", "backward", "off"),
    ("triangle", "forward", "off"),
    ("ellipse", "forward", "off"),
    ("triangle", "forward", "on"),
    ("ellipse", "backward", "on"),
    ("triangle", "backward", "off"),
    ("ellipse", "forward", "literal"),
    ("ellipse", "backward", "literal"),
]


@pytest.mark.parametrize("shape,direction,hyst", FAST)
def test_x1_after_10_cycles_matches_dop853_reference_within_1nm(shape, direction, hyst):
    _check(shape, direction, hyst, "DOP853")


@pytest.mark.slow
@pytest.mark.parametrize("shape,direction,hyst", SLOW)
def test_x1_after_10_cycles_matches_dop853_reference_within_1nm_more_cases(shape, direction, hyst):
    _check(shape, direction, hyst, "DOP853")


@pytest.mark.slow
@pytest.mark.long  # ~95 s of scipy's implicit Radau; the DOP853 reference runs in CI
@pytest.mark.parametrize("shape,direction,hyst", [("ellipse", "forward", "on")])
def test_x1_after_10_cycles_matches_radau_reference_within_1nm(shape, direction, hyst):
    _check(shape, direction, hyst, "Radau")


def test_fixed_body_rig_matches_reference():
    # eq. (6) with the literal (strong) hysteresis, 3 ellipse cycles.
    bw = HYSTERESIS["literal"]
    t_ref, y = reference.integrate(
        "ellipse", "forward", cycles=3, fixed_body=True, method="DOP853", **bw
    )
    tr = I.simulate_fixed_body(I.IDMParams(**bw), W.ellipse(), 3, ts=t_ref)
    assert np.ptp(y[:, 2]) > 1e-5
    np.testing.assert_allclose(tr.xp, y[:, 0], rtol=0, atol=1e-10)
    np.testing.assert_allclose(tr.h, y[:, 2], rtol=0, atol=1e-10)
