"""Least-squares solvers assembled from optimistix's parts (its descents and searches)."""

from __future__ import annotations

from collections.abc import Callable

import lineax as lx
import optimistix as optx
from jaxtyping import PyTree, Scalar


def _quiet(**_) -> None:
    """No verbose output (the host loop reports progress)."""


class GaussNewtonArmijo(optx.AbstractGaussNewton):
    r"""Gauss-Newton with a backtracking Armijo line search.

    Each step solves the linearised problem $\min_{\delta} \|J\delta + r\|$ (by an
    SVD: the minimum-norm step, so a parameter the data do not see, e.g. one pushed to
    its bound, leaves the solve finite) and backtracks along $\delta$ until the sum of squares falls
    by the Armijo fraction. The Gauss-Newton direction does not depend on how the
    parameters are scaled, so near an optimum it crosses the long, narrow valleys of
    this problem (`d33` against `alpha`, `sigma1` against `sigma2`: |correlation| >
    0.99) in a few steps, where Levenberg-Marquardt's isotropic damping creeps along
    them. Far from an optimum its full steps can leave the physical region: start it
    where a Levenberg-Marquardt fit has brought the parameters.
    """

    rtol: float
    atol: float
    norm: Callable[[PyTree], Scalar]
    descent: optx.NewtonDescent
    search: optx.BacktrackingArmijo
    verbose: Callable[..., None]

    def __init__(
        self,
        rtol: float,
        atol: float,
        norm=optx.max_norm,
        linear_solver: lx.AbstractLinearSolver = lx.SVD(),
        decrease_factor: float = 0.5,
        slope: float = 0.1,
    ):
        self.rtol = rtol
        self.atol = atol
        self.norm = norm
        self.descent = optx.NewtonDescent(linear_solver=linear_solver)
        self.search = optx.BacktrackingArmijo(decrease_factor=decrease_factor, slope=slope)
        self.verbose = _quiet
