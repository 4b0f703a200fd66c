r"""The fitting layer: least squares of model parameters to recordings, with optimistix.

One layer under identification, diagnosis and the learned term:

- :mod:`._specs` — which names are free, where they live, their transforms;
- :mod:`._problem` — the problem pytree (data, drives, weights) and the residual with
  its forward-mode Jacobian;
- :mod:`._solve` — an optimistix least-squares solver (Levenberg-Marquardt by default)
  stepped from the host, batched over lanes;
- :mod:`._stats` — standard errors and identifiability, the noise floor, BIC;
- :mod:`._fit` — :func:`fit`, :func:`fit_batch`, :class:`FitResult`;

Positive constants are fitted as $\log(\theta/\theta_{ref})$, the signed Bouc-Wen
parameters linearly; residuals are in micrometres inside the solver.
"""

from ._fit import (
    AT_NOISE as AT_NOISE,
    CONVERGED as CONVERGED,
    MAX_STEPS as MAX_STEPS,
    ODE_FAILED as ODE_FAILED,
    SOLVER_FAILED as SOLVER_FAILED,
    FitResult as FitResult,
    fit as fit,
    fit_batch as fit_batch,
)
from ._problem import (
    FAILED_PREDICTION as FAILED_PREDICTION,
    FIT_SOLVER as FIT_SOLVER,
    RESIDUAL_SCALE as RESIDUAL_SCALE,
    Problem as Problem,
    ResidualInfo as ResidualInfo,
    build_problem as build_problem,
    residual_function as residual_function,
)
from ._solvers import GaussNewtonArmijo as GaussNewtonArmijo
from ._specs import FitError as FitError
from ._stats import bic as bic, noise_floor as noise_floor, uncertainty as uncertainty

__all__ = [
    "FIT_SOLVER",
    "FitError",
    "FitResult",
    "GaussNewtonArmijo",
    "RESIDUAL_SCALE",
    "ResidualInfo",
    "bic",
    "fit",
    "fit_batch",
    "noise_floor",
    "residual_function",
]
