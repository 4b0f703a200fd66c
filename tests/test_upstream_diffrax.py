"""Watch an upstream problem: diffrax's reverse-mode gradient through the IDM's adaptive
solve disagrees with finite differences (patrick-kidger/diffrax issue 499, "Incorrect
gradient in toy adaptive ODE"; reproducer: scripts/diffrax_adaptive_grad.py, docs:
docs/performance.md, "Gradients").

idm_jax therefore differentiates in forward mode and builds ``jax.grad``'s rule from
forward-mode sensitivities. The reverse-mode test is expected to fail while diffrax is
affected; when it starts passing (XPASS), the custom rule may no longer be needed.
"""

import diffrax
import jax
import pytest

import idm_jax as I
from idm_jax import waveforms
from idm_jax._params import LITERAL_BOUC_WEN

RTOL = 1e-8  # the default tolerance of SolverConfig
MAX_STEPS = 8000
T_R = 5e-4
#: forward mode meets this at RTOL (measured: 0.4 %); reverse mode missed it by 400 %
TOL = 0.02


#: the loop this watch was measured on (the paper's literal Bouc-Wen values): dx1/dt_r =
#: 3.38e-3. With the package's default loop the derivative is 3.5x smaller (9.65e-4) and
#: forward mode at RTOL is 2.9 % off it (exact to 0.04 % at rtol 1e-11): the same
#: absolute error of the adaptive mesh, a larger share of a smaller derivative
P = I.IDMParams(**LITERAL_BOUC_WEN)


def x1_end(t_r, adjoint, rtol=RTOL):
    cfg = I.SolverConfig(
        solver=diffrax.Tsit5(), rtol=rtol, atol=rtol, adjoint=adjoint, max_steps=MAX_STEPS
    )
    return I.simulate_final(P, waveforms.triangle(t_r=t_r), 1, config=cfg).x1[-1]


@pytest.fixture(scope="module")
def reference():
    """Central differences of a tightly solved x1 (the mesh's noise is far below h)."""
    h, fm = 1e-8, diffrax.ForwardMode()
    return float((x1_end(T_R + h, fm, 1e-11) - x1_end(T_R - h, fm, 1e-11)) / (2 * h))


def test_forward_mode_gradient_matches_finite_differences(reference):
    g = float(jax.jacfwd(lambda a: x1_end(a, diffrax.ForwardMode()))(T_R))
    assert abs(g - reference) <= TOL * abs(reference), (g, reference)


def test_idm_jax_grad_matches_finite_differences(reference):
    # the package's default (adjoint=None): jax.grad through forward-mode sensitivities
    g = float(jax.grad(lambda a: x1_end(a, None))(T_R))
    assert abs(g - reference) <= TOL * abs(reference), (g, reference)


@pytest.mark.xfail(
    strict=False,
    reason="diffrax 0.7.2: reverse-mode (RecursiveCheckpointAdjoint) gradients through an "
    "adaptive solve of the IDM disagree with finite differences (diffrax issue 499)",
)
def test_diffrax_reverse_mode_gradient_matches_finite_differences(reference):
    g = float(jax.grad(lambda a: x1_end(a, diffrax.RecursiveCheckpointAdjoint()))(T_R))
    assert abs(g - reference) <= TOL * abs(reference), (g, reference)
