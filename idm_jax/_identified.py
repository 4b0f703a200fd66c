"""The outcome of :func:`idm_jax.identify`: its stages, the final fit with standard
errors that hold for coloured noise, and the noise check that decides `success`."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ._params import IDMParams
from .fit import FitResult
from .fit._specs import as_idm, make_specs
from .fit._stats import determined, robust_stderr

#: A recording counts as explained when its RMS residual is within this factor of its
#: noise estimate.
NOISE_TOLERANCE = 1.5


@dataclasses.dataclass
class Stage:
    """One stage of :func:`identify`: what it fitted and what it cost (the
    ``linearity`` stage: `free` the parameters probed, `starts` the points evaluated)."""

    name: str
    free: tuple[str, ...]
    recordings: tuple[str, ...]
    starts: int
    refined: int
    best_rmse: float
    time_s: float
    drive: str


@dataclasses.dataclass
class Identification:
    """The outcome of :func:`identify`.

    `fit` is the final joint :class:`~idm_jax.fit.FitResult` (values, standard errors,
    correlations, residuals, predictions); `noise` the noise estimate of each recording
    [m]; `success` whether the fit converged with every recording within
    :data:`NOISE_TOLERANCE` of its noise; `determined` the parameters the data pin;
    `starts` how many start points were tried; `drive` how the command was modelled.
    """

    fit: FitResult
    params: IDMParams
    stages: list[Stage]
    noise: dict[str, float]
    success: bool
    determined: list[str]
    starts: int
    drive: str
    warnings: list[str]
    time_s: float

    @property
    def values(self) -> dict[str, float]:
        return self.fit.values

    @property
    def stderr(self) -> dict[str, float]:
        return self.fit.stderr

    def summary(self) -> str:
        lines = [
            f"identified {len(self.fit.names)} parameters from {self.starts} starts "
            f"in {self.time_s:.1f} s ({'success' if self.success else 'FAILED'}; "
            f"drive: {self.drive})"
        ]
        for st in self.stages:
            if st.name == "linearity":
                probed = ", ".join(st.free) or "none"
                lines.append(
                    f"  stage linearity: probed {probed} ({st.starts} points), {st.time_s:.1f} s"
                )
                continue
            lines.append(
                f"  stage {st.name}: {len(st.free)} free, {st.starts} starts, "
                f"{st.refined} refined, rmse {st.best_rmse * 1e9:.2f} nm, "
                f"{st.time_s:.1f} s"
            )
        for n in self.fit.names:
            mark = "" if n in self.determined else "  (not determined)"
            lines.append(f"  {n:>8s} = {self.fit.values[n]: .6g} +- {self.fit.stderr[n]:.3g}{mark}")
        for k, v in self.fit.rmse.items():
            lines.append(f"  rmse {k}: {v * 1e9:.2f} nm = {v / self.noise[k]:.2f} x noise")
        lines += [f"  warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def _period_blocks(recordings) -> list[np.ndarray]:
    """Indices, among the fitted samples (:meth:`~idm_jax.io.Recording.fit_weights`)
    in the stacked order, of every drive period of every recording."""
    blocks, i = [], 0
    for rec in recordings:
        fitted = np.flatnonzero(rec.fit_weights() > 0)
        n = fitted.size
        per = max(int(round(rec.period() / rec.dt)), 8)
        edges = list(range(0, n, per))
        blocks += [np.arange(i + a, i + min(a + per, n)) for a in edges if n - a >= per // 2]
        i += n
    return blocks


def robust(final: FitResult, recordings) -> FitResult:
    """`final` with standard errors that hold for coloured noise: the larger of the
    white-noise ones and the period-block sandwich (:func:`idm_jax.fit._stats.robust_stderr`)."""
    blocks = _period_blocks(recordings)
    if len(blocks) <= 2 * len(final.names) or not np.all(np.isfinite(final.jacobian)):
        return final
    r = np.concatenate([final.residuals[rec.name][rec.fit_weights() > 0] for rec in recordings])
    if r.size != final.jacobian.shape[0]:  # weights other than the recordings' own
        return final
    rob = robust_stderr(final.jacobian, r, blocks)
    stderr = {n: float(max(final.stderr[n], rob[i])) for i, n in enumerate(final.names)}
    specs = make_specs(as_idm(final.model), final.names)
    return dataclasses.replace(
        final, stderr=stderr, determined=determined(final.values, stderr, specs)
    )


def finish(final: FitResult, stages, n_tried, drive, t_el, notes=()) -> Identification:
    warnings = list(notes) + list(final.warnings)
    noise = {k: float(v) for k, v in final.noise.items()}
    bad = {
        k: final.rmse[k] / noise[k] if noise[k] > 0 else math.inf
        for k in final.rmse
        if not (noise[k] > 0 and final.rmse[k] <= NOISE_TOLERANCE * noise[k])
    }
    for k, ratio in bad.items():
        warnings.append(
            f"{k}: the fitted model leaves {ratio:.1f}x the noise "
            f"({final.rmse[k] * 1e9:.2f} nm against {noise[k] * 1e9:.2f} nm): "
            f"the model misses something there (run `idm diagnose`)"
        )
    success = bool(final.success and not bad)
    params = final.model if isinstance(final.model, IDMParams) else final.model.params
    return Identification(
        fit=final,
        params=params,
        stages=stages,
        noise=noise,
        success=success,
        determined=list(final.determined),
        starts=int(n_tried),
        drive=drive,
        warnings=warnings,
        time_s=t_el,
    )
