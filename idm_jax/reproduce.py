r"""Reproduce Section 6 of the paper: Figs. 8a-d and 9a-d, and the reproduction table.

The paper's claims, checked here with the model of docs/model.md:

1. hysteresis reduces the main body's displacement (Fig. 8b), by 9.4 % (Section 6.1);
2. the ellipse drive steps further than the triangle, forward (Fig. 9b) and backward
   (Fig. 9d).

**The paper's defect 3 (docs/model.md).** Read literally (`h` in metres, `V` in volts),
the identified `alpha = 10, beta = 0.06 /V, gamma = -0.06 /V` make `k_p h` about nine times `F_p`:
the PE's effective stroke reverses and the main body runs *backwards*, about 14 um per
cycle on the forward ellipse drive. We report that, and use instead the values that
reproduce the paper's 9.4 % loss. The paper's identification must have scaled its
regressor (defect 2 of docs/model.md: with SI units $|\phi|^2 \approx 10^{-14}$); a common
factor on the regressor divides all three identified parameters by the same number, so
we keep the paper's ratios `alpha : beta : gamma = 10 : 0.06 : -0.06` and look for the
one scale `s` with `theta = s (10, 0.06, -0.06)` that gives the 9.4 % loss (a bracketed
secant search on `s`). As a cross-check we also report the `alpha` that gives 9.4 %
with `beta`, `gamma` kept at their literal values.

"Step per cycle" is the mean advance of x1 per period over the last half of the run
(the first two cycles are a start-up transient). "Displacement loss" is
$100\,(1 - \text{step}_\text{hysteresis} / \text{step}_\text{no hysteresis})$ on the
forward ellipse drive.

Entry points: :func:`run_reproduction` (numbers and trajectories),
:func:`make_figures` (the PNGs), :func:`write_reproduction` (everything, as
``idm reproduce --out DIR`` does).
"""

from __future__ import annotations

import importlib
import importlib.util
import json
from pathlib import Path
from typing import Callable

import numpy as np

from ._params import LITERAL_BOUC_WEN as LITERAL_BOUC_WEN, IDMParams
from ._reproduce_figures import (
    FIGURES as FIGURES,
    figures as figures,
    make_figures as make_figures,
)
from ._reproduce_report import _clean, _json_default, _markdown
from ._reproduce_setup import (
    PAPER_COMPENSATED_LOSS_PERCENT as PAPER_COMPENSATED_LOSS_PERCENT,
    PAPER_LOSS_PERCENT as PAPER_LOSS_PERCENT,
    WAVEFORM_KEYS as WAVEFORM_KEYS,
    Reproduction as Reproduction,
    bouc_wen_scaled as bouc_wen_scaled,
    drive as drive,
    step_per_cycle as step_per_cycle,
)
from ._simulate import Trajectory, simulate

OUTPUT_FILES = tuple(FIGURES) + ("reproduction.json", "reproduction.md")
# written by idm_jax.compensator.reproduction_entry, when that module is installed
COMPENSATOR_FILES = ("fig10_compensator.png",)


class _Runner:
    """Simulations on one shared grid of save times (so jit compiles once per direction)."""

    def __init__(self, cycles: int, n_per_cycle: int):
        self.cycles, self.n_per_cycle = int(cycles), int(n_per_cycle)
        self.count = 0

    def __call__(self, params: IDMParams, key: str) -> Trajectory:
        self.count += 1
        return simulate(params, drive(key), self.cycles, n_per_cycle=self.n_per_cycle)

    def step(self, params, key="ellipse_forward") -> float:
        return step_per_cycle(self(params, key), self.cycles)


def _loss_percent(step_h: float, step_0: float) -> float:
    return 100.0 * (1.0 - step_h / step_0)


def _secant_search(f, lo: float, hi: float, target: float, tol: float = 1e-3, max_iter: int = 30):
    """Solve f(x) = target for a monotone f on [lo, hi] (Illinois regula falsi)."""
    flo, fhi = f(lo) - target, f(hi) - target
    if flo * fhi > 0:
        raise RuntimeError(
            f"target {target} not bracketed on [{lo}, {hi}]: f - target = {flo}, {fhi}"
        )
    side = 0
    x = lo
    for _ in range(max_iter):
        x = (lo * fhi - hi * flo) / (fhi - flo)
        fx = f(x) - target
        if abs(fx) < tol:
            break
        if fx * fhi > 0:
            hi, fhi = x, fx
            if side == -1:
                flo /= 2
            side = -1
        else:
            lo, flo = x, fx
            if side == 1:
                fhi /= 2
            side = 1
    return x, fx + target


def _quiet(message: str) -> None:
    pass


def run_reproduction(
    cycles: int = 10,
    n_per_cycle: int = 300,
    target_loss: float = PAPER_LOSS_PERCENT,
    base: IDMParams | None = None,
    progress: Callable[[str], None] | None = None,
) -> Reproduction:
    """Simulate Section 6 and search the Bouc-Wen scale that gives `target_loss` percent.

    Returns a :class:`Reproduction`; ``summary`` holds ``step_per_cycle_um`` (chosen
    parameters), ``step_per_cycle_um_no_hysteresis``, ``hysteresis_displacement_loss_percent``,
    ``literal`` / ``chosen`` Bouc-Wen values with what they give, the claims and ``parameters``.
    `progress`, if given, is called with a line saying what is being done.
    """
    say = _quiet if progress is None else progress
    if cycles < 4:
        raise ValueError(
            f"cycles must be >= 4 (two start-up cycles, then a steady state), got {cycles}"
        )
    base = IDMParams() if base is None else base
    run = _Runner(cycles, n_per_cycle)
    p_none = base.replace(alpha=0.0, beta=0.0, gamma=0.0)
    p_lit = base.replace(**LITERAL_BOUC_WEN)

    say(
        f"simulating the 4 drives without hysteresis, {cycles} cycles each (the first "
        f"simulation compiles)"
    )
    trajs = {("none", k): run(p_none, k) for k in WAVEFORM_KEYS}
    step0 = {k: step_per_cycle(trajs[("none", k)], cycles) for k in WAVEFORM_KEYS}
    s0 = step0["ellipse_forward"]

    # Common scale of the paper's (alpha, beta, gamma) giving the target loss.
    def loss_of_scale(s):
        return _loss_percent(run.step(bouc_wen_scaled(s, base)), s0)

    say(f"searching the Bouc-Wen scale that gives the {target_loss:g} % displacement loss")
    hi = 0.02
    while loss_of_scale(hi) < target_loss and hi < 1.0:
        hi *= 2
    scale, loss_scale = _secant_search(loss_of_scale, 0.0, hi, target_loss)
    p_chosen = bouc_wen_scaled(scale, base)
    # The sign and monotonicity of the loss are not fitted: check them on a grid.
    grid = [(f * scale, loss_of_scale(f * scale)) for f in (0.25, 0.5, 2.0, 4.0)]
    grid = sorted(grid + [(scale, loss_scale)])

    # Cross-check: alpha alone, beta and gamma literal.
    def loss_of_alpha(a):
        return _loss_percent(run.step(base.replace(alpha=a, beta=0.06, gamma=-0.06)), s0)

    say(f"scale {scale:.4g} ({loss_scale:.3f} % loss); cross-check: alpha alone")
    alpha_only, loss_alpha = _secant_search(loss_of_alpha, 0.0, 10 * hi, target_loss)

    say("simulating the 4 drives with the chosen and with the literal Bouc-Wen values")
    for k in WAVEFORM_KEYS:
        trajs[("chosen", k)] = run(p_chosen, k)
        trajs[("literal", k)] = run(p_lit, k)
    steps = {
        lab: {k: step_per_cycle(trajs[(lab, k)], cycles) for k in WAVEFORM_KEYS}
        for lab in ("none", "chosen", "literal")
    }
    loss = _loss_percent(steps["chosen"]["ellipse_forward"], s0)

    tl = trajs[("literal", "ellipse_forward")]
    kh = float(np.max(np.abs(np.asarray(p_lit.k_p * tl.h))))
    Fp = float(np.max(np.abs(np.asarray(tl.F_p))))

    um = lambda d: {k: round(v * 1e6, 6) for k, v in d.items()}  # noqa: E731
    ell_f, tri_f = steps["chosen"]["ellipse_forward"], steps["chosen"]["triangle_forward"]
    ell_b, tri_b = steps["chosen"]["ellipse_backward"], steps["chosen"]["triangle_backward"]
    claims = [
        {
            "claim": "hysteresis reduces the displacement of the main body (Fig. 8b)",
            "confirmed": bool(0 < ell_f < s0),
            "evidence": f"forward ellipse: {s0 * 1e6:.4f} um/cycle without hysteresis, "
            f"{ell_f * 1e6:.4f} um/cycle with it ({loss:.2f} % loss; the size of "
            f"the loss is fitted through the Bouc-Wen scale, its sign is not: it is "
            f"positive and grows with the scale, "
            f"{', '.join(f'{b:.2f} %' for _, b in grid)} at "
            f"{', '.join(f'{a / scale:g}' for a, _ in grid)} x the chosen scale)",
        },
        {
            "claim": "the literal Bouc-Wen values (alpha=10, beta=0.06, gamma=-0.06) give the "
            "paper's 9.4 % loss",
            "confirmed": bool(
                abs(_loss_percent(steps["literal"]["ellipse_forward"], s0) - PAPER_LOSS_PERCENT)
                < 1.0
            ),
            "evidence": f"they give {steps['literal']['ellipse_forward'] * 1e6:.3f} um/cycle on "
            f"the forward ellipse (the body runs backwards); max k_p h / max F_p = "
            f"{kh / Fp:.2f}",
        },
        {
            "claim": "the ellipse drive beats the triangle in forward motion (Fig. 9b)",
            "confirmed": bool(ell_f > tri_f and ell_f > 0),
            "evidence": f"ellipse {ell_f * 1e6:.4f} um/cycle vs triangle {tri_f * 1e6:.4f} "
            f"um/cycle (ratio {ell_f / tri_f:.2f})",
        },
        {
            "claim": "the ellipse drive beats the triangle in backward motion (Fig. 9d)",
            "confirmed": bool(ell_b < tri_b and ell_b < 0),
            "evidence": f"ellipse {ell_b * 1e6:.4f} um/cycle vs triangle {tri_b * 1e6:.4f} "
            f"um/cycle (ratio {ell_b / tri_b:.2f})",
        },
    ]
    summary = {
        "step_per_cycle_um": um(steps["chosen"]),
        "step_per_cycle_um_no_hysteresis": um(steps["none"]),
        "hysteresis_displacement_loss_percent": round(loss, 4),
        "paper_displacement_loss_percent": PAPER_LOSS_PERCENT,
        "literal": {
            **LITERAL_BOUC_WEN,
            "step_per_cycle_um": um(steps["literal"]),
            "hysteresis_displacement_loss_percent": round(
                _loss_percent(steps["literal"]["ellipse_forward"], s0), 2
            ),
            "max_kp_h_over_max_Fp": round(kh / Fp, 3),
        },
        "chosen": {
            "alpha": float(p_chosen.alpha),
            "beta": float(p_chosen.beta),
            "gamma": float(p_chosen.gamma),
            "scale_of_literal": scale,
            "loss_vs_scale": [{"scale": a, "loss_percent": round(b, 4)} for a, b in grid],
            "rule": "(alpha, beta, gamma) = scale * (10, 0.06, -0.06): the paper's identified "
            "values divided by one common regressor scaling, the scale chosen so that "
            "the forward-ellipse displacement loss is 9.4 %",
            "hysteresis_displacement_loss_percent": round(loss, 4),
        },
        "alternative_alpha_only": {
            "alpha": alpha_only,
            "beta": 0.06,
            "gamma": -0.06,
            "hysteresis_displacement_loss_percent": round(loss_alpha, 4),
            "note": "alpha alone scaled, beta and gamma literal: h saturates within ~8 V of "
            "each reversal (a nearly rectangular loop); not used",
        },
        "claims": claims,
        "method": {
            "cycles": cycles,
            "step_per_cycle": f"mean advance of x1 per period over the last {max(1, cycles // 2)} "
            "cycles (after the start-up transient)",
            "loss": "100 (1 - step_with_hysteresis / step_without) on the forward ellipse",
            "drive": "V_max = 100 V, T = 3 ms, t_r = 0.5 ms",
            "simulations": run.count,
        },
        "parameters": p_chosen.to_floats(),
    }
    return Reproduction(
        summary=summary,
        trajectories=trajs,
        params={"none": p_none, "chosen": p_chosen, "literal": p_lit},
        cycles=cycles,
    )


def compensator_entry(params: IDMParams, out_dir) -> dict | None:
    """``idm_jax.compensator.reproduction_entry(params, out_dir)`` if that module exists."""
    if importlib.util.find_spec("idm_jax.compensator") is None:
        return None
    mod = importlib.import_module("idm_jax.compensator")
    fn = getattr(mod, "reproduction_entry", None)
    if fn is None:
        return None
    return dict(fn(params, Path(out_dir)))


def existing_outputs(out_dir) -> list[Path]:
    """The files of a reproduction that already exist in `out_dir`."""
    out_dir = Path(out_dir)
    return [out_dir / f for f in OUTPUT_FILES + COMPENSATOR_FILES if (out_dir / f).exists()]


def write_reproduction(
    out_dir,
    force: bool = False,
    cycles: int = 10,
    n_per_cycle: int = 300,
    target_loss: float = PAPER_LOSS_PERCENT,
    compensator: bool = True,
    progress: Callable[[str], None] | None = None,
    meta: dict | None = None,
) -> Reproduction:
    """Run the reproduction and write the PNGs, ``reproduction.json`` and ``reproduction.md``.

    Refuses (``FileExistsError``) to overwrite any of those files unless `force`.
    `progress` (a callable taking a line) hears what is being done; `meta` (e.g. the
    package version and the command line) is merged into ``reproduction.json``.
    """
    say = _quiet if progress is None else progress
    out_dir = Path(out_dir)
    clash = existing_outputs(out_dir)
    if clash and not force:
        raise FileExistsError(
            f"{out_dir} already holds {', '.join(p.name for p in clash[:3])}"
            f"{' ...' if len(clash) > 3 else ''}: refusing to overwrite (pass --force or "
            f"choose another directory)"
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    rep = run_reproduction(
        cycles=cycles, n_per_cycle=n_per_cycle, target_loss=target_loss, progress=progress
    )
    say(f"drawing the figures into {out_dir}")
    make_figures(rep, out_dir)
    if compensator:
        say("the feedforward compensator (Fig. 10)")
        extra = compensator_entry(rep.params["chosen"], out_dir)
        if extra:
            rep.summary.update(extra)
    if meta:
        rep.summary.update(meta)
    (out_dir / "reproduction.json").write_text(
        json.dumps(_clean(rep.summary), indent=2, default=_json_default) + "\n"
    )
    (out_dir / "reproduction.md").write_text(_markdown(rep.summary))
    return rep


__all__ = [
    "FIGURES",
    "LITERAL_BOUC_WEN",
    "PAPER_LOSS_PERCENT",
    "Reproduction",
    "WAVEFORM_KEYS",
    "bouc_wen_scaled",
    "drive",
    "figures",
    "make_figures",
    "run_reproduction",
    "step_per_cycle",
    "write_reproduction",
]
