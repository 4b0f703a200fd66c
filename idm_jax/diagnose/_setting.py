"""What every refit of one diagnosis shares: :class:`Setting`."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from .._multistart import IDENTIFY_CONFIG
from .._stage import CHI2_TOL, DECREMENT_TOL
from ..fit import FitError, fit
from ._progress import _log


@dataclasses.dataclass
class Setting:
    """The fixed setting of a diagnosis's rounds: the recordings the fits see (`recs`),
    those they are judged on too (`everything`: with the validation-only ones), the
    number of samples seen `n`, whether validate samples judge the refits
    (`validating`), the Levenberg-Marquardt limits (`rtol`, `atol`, `max_steps`), the
    progress switch with its clock `t0`, the `timings` [s] the report gives, and the
    duration [s] of every refit so far (`refit_times`: the progress line's estimate of
    the time left)."""

    recs: list
    everything: list
    n: int
    validating: bool
    rtol: float
    atol: float
    max_steps: int
    progress: bool
    t0: float
    timings: dict
    refit_times: list = dataclasses.field(default_factory=list)

    def log(self, msg: str) -> None:
        _log(self.progress, msg, self.t0)

    def refit(self, model, free):
        """A Levenberg-Marquardt refit of `model` with `free` (None when it fails or its
        cost is not finite), solved and stopped as the baseline's identification is
        (:data:`~idm_jax._multistart.IDENTIFY_CONFIG`; converged once an accepted step
        gains less than :data:`~idm_jax._stage.CHI2_TOL` residual variances with the
        Gauss-Newton decrement below :data:`~idm_jax._stage.DECREMENT_TOL`, or once its
        steps stall there): the same model is compared on the same ODE solves, and a
        refit does not spend its last steps shrinking the trust region at an optimum it
        has found (measured: 25 of a refit's 40 steps, half its time)."""
        start = time.perf_counter()
        try:
            res = fit(
                model,
                self.recs,
                list(free),
                max_steps=self.max_steps,
                rtol=self.rtol,
                atol=self.atol,
                progress=self.progress,
                throw=False,
                config=IDENTIFY_CONFIG,
                chi2_tol=CHI2_TOL,
                decrement_tol=DECREMENT_TOL,
            )
        except FitError as exc:
            self.log(f"refit failed: {exc}")
            return None
        finally:
            self.refit_times.append(time.perf_counter() - start)
        return res if np.isfinite(res.cost) else None
