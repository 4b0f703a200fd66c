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

import dataclasses
import importlib
import importlib.util
import json
import math
from pathlib import Path
from typing import Callable

import numpy as np

from . import waveforms
from ._params import LITERAL_BOUC_WEN, IDMParams
from ._simulate import Trajectory, simulate

PAPER_LOSS_PERCENT = 9.4
PAPER_COMPENSATED_LOSS_PERCENT = 0.15
WAVEFORM_KEYS = ("ellipse_forward", "triangle_forward", "ellipse_backward", "triangle_backward")
FIGURES = {
    "fig8a_voltage.png": "Fig. 8a: the designed (ellipse) input voltage",
    "fig8b_displacement_hysteresis.png": "Fig. 8b: x1 with and without hysteresis",
    "fig8c_hysteresis_loop.png": "Fig. 8c: piezoelectric force vs voltage (hysteresis loop)",
    "fig8d_friction_force.png": "Fig. 8d: Leuven friction force",
    "fig9a_forward_voltages.png": "Fig. 9a: forward ellipse and triangle voltages",
    "fig9b_forward_displacements.png": "Fig. 9b: forward displacements",
    "fig9c_backward_voltages.png": "Fig. 9c: backward ellipse and triangle voltages",
    "fig9d_backward_displacements.png": "Fig. 9d: backward displacements",
    "defect3_literal_bouc_wen.png": "Defect 3: x1 with the literal Bouc-Wen values",
}
OUTPUT_FILES = tuple(FIGURES) + ("reproduction.json", "reproduction.md")
# written by idm_jax.compensator.reproduction_entry, when that module is installed
COMPENSATOR_FILES = ("fig10_compensator.png",)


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


@dataclasses.dataclass
class Reproduction:
    """Numbers (``summary``, the reproduction.json content) and the trajectories behind them."""

    summary: dict
    trajectories: dict  # (label, waveform key) -> Trajectory
    params: dict  # label -> IDMParams ("none", "chosen", "literal")
    cycles: int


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


# Figures -------------------------------------------------------------------------


def _figure(nrows: int = 1, ncols: int = 1, figsize=(5, 3.4)):
    """A standalone :class:`matplotlib.figure.Figure` (no pyplot, no backend switch)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="tight")
    return fig, fig.subplots(nrows, ncols)


def figures(rep: Reproduction) -> dict:
    """The figures of :data:`FIGURES` as ``{file name: matplotlib.figure.Figure}``.

    The figures are not registered with pyplot (display one in a notebook by leaving it
    last in a cell, or save it with ``fig.savefig``); :func:`make_figures` writes them.
    """
    tr = rep.trajectories
    ms, um = 1e3, 1e6
    figs: dict = {}

    def save(fig, name):
        figs[name] = fig

    ef = tr[("chosen", "ellipse_forward")]
    t = np.asarray(ef.t)
    T = float(t[-1]) / rep.cycles
    one = t <= T * (1 + 1e-9)

    fig, ax = _figure()
    ax.plot(t[one] * ms, np.asarray(ef.V)[one], "b-")
    ax.plot([0.5], [0.0], "ko")
    ax.annotate("ellipse centre (0.5 ms, 0 V)", (0.5, 0), (0.8, 8))
    ax.set(xlabel="t [ms]", ylabel="V [V]", title="Fig. 8a: input voltage (ellipse)")
    ax.grid(alpha=0.3)
    save(fig, "fig8a_voltage.png")

    fig, ax = _figure()
    e0 = tr[("none", "ellipse_forward")]
    ax.plot(np.asarray(e0.t) * ms, np.asarray(e0.x1) * um, "k-", label="without hysteresis")
    ax.plot(t * ms, np.asarray(ef.x1) * um, "r--", label="with hysteresis")
    loss = rep.summary["hysteresis_displacement_loss_percent"]
    ax.set(xlabel="t [ms]", ylabel="x1 [um]", title=f"Fig. 8b: main body ({loss:.1f} % loss)")
    ax.legend()
    ax.grid(alpha=0.3)
    save(fig, "fig8b_displacement_hysteresis.png")

    p = rep.params["chosen"]
    last2 = t >= t[-1] - 2 * T - 1e-12
    V = np.asarray(ef.V)
    Fp_eff = np.asarray(ef.F_p) - float(p.k_p) * np.asarray(ef.h)
    fig, (ax, ax2) = _figure(1, 2, figsize=(8, 3.4))
    ax.plot(V[last2], np.asarray(ef.F_p)[last2], "k:", label=r"$F_p = k_p d_{33} V$")
    ax.plot(V[last2], Fp_eff[last2], "r-", label=r"$F_p - k_p h$")
    ax.set(xlabel="V [V]", ylabel="force [N]", title="Fig. 8c: PE force vs voltage")
    ax.legend()
    ax.grid(alpha=0.3)
    ax2.plot(V[last2], float(p.k_p) * np.asarray(ef.h)[last2], "r-")
    ax2.set(xlabel="V [V]", ylabel=r"$k_p h$ [N]", title="the force lost to hysteresis")
    ax2.grid(alpha=0.3)
    save(fig, "fig8c_hysteresis_loop.png")

    fig, ax = _figure()
    ax.plot(t[last2] * ms, np.asarray(ef.F_f)[last2], "b-", lw=0.8)
    ax.axhline(float(p.F_s), color="k", ls=":", lw=0.8)
    ax.axhline(-float(p.F_s), color="k", ls=":", lw=0.8, label=r"$\pm F_s$")
    ax.set(xlabel="t [ms]", ylabel="F_f [N]", title="Fig. 8d: Leuven friction force")
    ax.legend()
    ax.grid(alpha=0.3)
    save(fig, "fig8d_friction_force.png")

    for direction, (fa, fb) in {"forward": ("9a", "9b"), "backward": ("9c", "9d")}.items():
        e = tr[("chosen", f"ellipse_{direction}")]
        r = tr[("chosen", f"triangle_{direction}")]
        te = np.asarray(e.t)
        fig, ax = _figure()
        ax.plot(te[one] * ms, np.asarray(e.V)[one], "b-", label="ellipse")
        ax.plot(te[one] * ms, np.asarray(r.V)[one], "g--", label="triangle")
        ax.set(xlabel="t [ms]", ylabel="V [V]", title=f"Fig. {fa}: {direction} drives")
        ax.legend()
        ax.grid(alpha=0.3)
        save(fig, f"fig{fa}_{direction}_voltages.png")

        fig, ax = _figure()
        se = rep.summary["step_per_cycle_um"][f"ellipse_{direction}"]
        sr = rep.summary["step_per_cycle_um"][f"triangle_{direction}"]
        ax.plot(te * ms, np.asarray(e.x1) * um, "b-", label=f"ellipse ({se:+.3f} um/cycle)")
        ax.plot(te * ms, np.asarray(r.x1) * um, "g--", label=f"triangle ({sr:+.3f} um/cycle)")
        ax.set(xlabel="t [ms]", ylabel="x1 [um]", title=f"Fig. {fb}: {direction} displacements")
        ax.legend()
        ax.grid(alpha=0.3)
        save(fig, f"fig{fb}_{direction}_displacements.png")

    fig, ax = _figure()
    tl = tr[("literal", "ellipse_forward")]
    ax.plot(np.asarray(e0.t) * ms, np.asarray(e0.x1) * um, "k-", label="no hysteresis")
    ax.plot(t * ms, np.asarray(ef.x1) * um, "r--", label="chosen (9.4 % loss)")
    ax.plot(
        np.asarray(tl.t) * ms,
        np.asarray(tl.x1) * um,
        "m-.",
        label="literal alpha=10, beta=-gamma=0.06",
    )
    ax.set(xlabel="t [ms]", ylabel="x1 [um]", title="Defect 3: literal Bouc-Wen values")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    save(fig, "defect3_literal_bouc_wen.png")
    return figs


def make_figures(rep: Reproduction, out_dir) -> list[Path]:
    """Write the PNGs of :data:`FIGURES` into `out_dir`; returns their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, fig in figures(rep).items():
        path = out_dir / name
        fig.savefig(path, dpi=110)
        written.append(path)
    return written


# Report --------------------------------------------------------------------------


def _markdown(summary: dict) -> str:
    s, s0 = summary["step_per_cycle_um"], summary["step_per_cycle_um_no_hysteresis"]
    lit, ch = summary["literal"], summary["chosen"]
    lines = [
        "# Reproduction of Section 6 (Figs. 8 and 9)",
        "",
        f"Model: docs/model.md with the chosen Bouc-Wen values alpha = {ch['alpha']:.5g}, "
        f"beta = {ch['beta']:.4g} 1/V, gamma = {ch['gamma']:.4g} 1/V; drive 100 V, T = 3 ms, "
        f"t_r = 0.5 ms; {summary['method']['cycles']} cycles, step per cycle = "
        f"{summary['method']['step_per_cycle']}.",
        "",
        "| drive | step per cycle, no hysteresis [um] | with hysteresis (chosen) [um] | "
        "literal alpha=10 [um] |",
        "|---|---|---|---|",
    ]
    for k in WAVEFORM_KEYS:
        lines.append(
            f"| {k.replace('_', ' ')} | {s0[k]:+.4f} | {s[k]:+.4f} | "
            f"{lit['step_per_cycle_um'][k]:+.3f} |"
        )
    lines += ["", "## The paper's claims", ""]
    for c in summary["claims"]:
        verdict = "**confirmed**" if c["confirmed"] else "**refuted**"
        lines.append(f"- {c['claim']}: {verdict}. {c['evidence']}.")
    lines += [
        "",
        "## Defect 3: the literal Bouc-Wen values",
        "",
        f"Read literally (h in m, V in V), alpha = 10, beta = 0.06, gamma = -0.06 make "
        f"max k_p h = {lit['max_kp_h_over_max_Fp']:.2f} x max F_p (so F_p - k_p h is about -9 F_p "
        f"on the rise): the effective stroke "
        f"d33 V - h reverses, and the forward ellipse drive moves the body "
        f"{lit['step_per_cycle_um']['ellipse_forward']:+.2f} um per cycle (a "
        f'{lit["hysteresis_displacement_loss_percent"]:.0f} % "loss"), not the paper\'s '
        f"9.4 % loss.",
        "",
        f"Chosen: {ch['rule']}. The search gives scale = {ch['scale_of_literal']:.6g}, i.e. "
        f"alpha = {ch['alpha']:.5g}, beta = {ch['beta']:.4g}, gamma = {ch['gamma']:.4g}, and a "
        f"loss of {ch['hysteresis_displacement_loss_percent']:.3f} %. Why: defect 2 of "
        f"docs/model.md "
        f"shows the paper's identification cannot have used the SI regressor, and a common "
        f"factor on the regressor rescales all three identified values together, so the "
        f"paper's ratios are kept and one number is fitted to the one number the paper gives.",
        "",
        f"Cross-check (not used): scaling alpha alone with the literal beta, gamma gives "
        f"9.4 % at alpha = {summary['alternative_alpha_only']['alpha']:.5g}; then h "
        f"saturates within ~8 V of each voltage reversal (a nearly rectangular loop).",
    ]
    if "compensated_displacement_loss_percent" in summary:
        lines += [
            "",
            "## Compensator",
            "",
            f"With the feedforward compensator the loss is "
            f"{summary['compensated_displacement_loss_percent']:.3f} % (paper: 0.15 %).",
        ]
    lines += ["", "Regenerate: `idm reproduce --out DIR` (see `idm reproduce --help`).", ""]
    return "\n".join(lines)


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if hasattr(x, "item"):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def _clean(obj):
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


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
