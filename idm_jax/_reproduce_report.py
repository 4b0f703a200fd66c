"""The written report of the reproduction (:mod:`idm_jax.reproduce`): the text of
``reproduction.md`` and the JSON form of ``reproduction.json``."""

from __future__ import annotations

import math

import jax
import numpy as np

from ._reproduce_setup import WAVEFORM_KEYS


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
    if isinstance(x, (np.generic, jax.Array)):  # a NumPy scalar or a (0-d) JAX array
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def _clean(obj):
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
