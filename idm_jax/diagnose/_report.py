"""The diagnosis report (docs/data-formats.md), the verdict for a person, and the plots."""

from __future__ import annotations

import math

from ._locate import trend_phrases
from ._rule import _rho


def _clean(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def effect_params(fitres, name) -> dict:
    """The report's params of an effect: its `report()` at the fitted values."""
    for e in fitres.model.effects:
        if e.name == name:
            return {k: _clean(v) for k, v in e.report().items()}
    return {}


def make_report(d) -> dict:
    """The report's keys (docs/data-formats.md): baseline, located, detected,
    unmodelled, final; ``validate_rmse`` in baseline and final when the case has
    validate samples, ``rig`` when a fixed-body record is simulated quasi-statically,
    ``learned`` when a learned term was fitted."""
    held = d.validate or {}
    extra_b, extra_f = {}, {}
    if d.validate:
        for out, k in ((extra_b, "baseline"), (extra_f, "final")):
            out["validate_rmse"] = _clean(held[k])
            out["validate_rmse_by_recording"] = {
                n: _clean(v) for n, v in held.get(f"{k}_by_recording", {}).items()
            }
    rig = {"rig": dict(d.rig)} if "quasi_static" in d.rig.values() else {}
    return {
        "baseline": {
            "rmse": float(d.baseline.rmse_total),
            **extra_b,
            "params": {k: float(v) for k, v in d.baseline.values.items()},
        },
        "located": [
            {
                "recording": e["recording"],
                "phase": e["phase"],
                "t_start": float(e["t_start"]),
                "t_end": float(e["t_end"]),
                "share": float(e["share"]),
            }
            for e in d.location.located
        ],
        # params at the selected (final) model: with two effects, the second refit
        # also corrects the first one's values
        "detected": [
            {
                "effect": st.effect,
                "params": effect_params(d.final, st.effect),
                "delta_bic": float(st.delta_bic),
                "rmse": float(st.fit.rmse_total),
                "alternatives": [{"effect": e, "delta_bic": float(b)} for e, b in st.alternatives],
            }
            for st in d.detected
        ],
        "unmodelled": bool(d.unmodelled),
        "final": {"rmse": float(d.final.rmse_total), **extra_f},
        **rig,
        **_learned(d),
    }


def _learned(d) -> dict:
    """The ``learned`` section (idm_jax.neural) when the diagnosis fitted one."""
    if d.learned is None:
        return {}
    from ..neural import report_section

    return {"learned": report_section(d.learned)}


def _fmt_param(fitres, name, field, value):
    key = f"{name}.{field}"
    err = fitres.stderr.get(key)
    if field == "f_c":
        tkey = f"{name}.tau"
        tau, etau = fitres.values.get(tkey), fitres.stderr.get(tkey)
        if tau and etau is not None and math.isfinite(etau):
            return f"f_c = {value / 1e3:.3g} kHz +- {value * etau / tau / 1e3:.2g}"
        return f"f_c = {value / 1e3:.3g} kHz"
    if err is not None and math.isfinite(err):
        return f"{field} = {value:.3g} +- {err:.2g}"
    return f"{field} = {value:.3g}"


def _physics(name: str, ps: dict) -> str:
    """What an effect's fitted values say, in a physicist's words ('' if nothing more
    than its parameters)."""
    if name == "piezo_creep" and ps.get("tau_c") and ps.get("k_c") is not None:
        return (
            f"the response creeps: a first-order lag of tau = {ps['tau_c']:.3g} s carries "
            f"{100 * abs(ps['k_c']) / (1 + abs(ps['k_c'])):.0f} % of the static stroke"
        )
    if name == "rate_dependent_hysteresis" and ps.get("k_r") is not None:
        return f"the loop is rate dependent: the hysteresis grows by k_r = {ps['k_r']:.3g}"
    if name == "sensor_gain" and ps.get("c2") is not None and ps.get("g") is not None:
        return (
            f"the reading is not linear in the stroke (gain error {100 * ps['g']:.2g} %, "
            f"quadratic c2 = {ps['c2']:.3g}); on a fixed-body record with no second sensor "
            "a d33 that changes along the stroke looks the same"
        )
    if name == "sensor_lowpass" and ps.get("f_n"):
        return (
            f"the sensor lags: a second-order stage of natural frequency "
            f"{ps['f_n']:.3g} Hz, damping ratio {ps['zeta']:.2g}"
        )
    if name == "sensor_lowpass" and ps.get("tau"):
        return f"the sensor lags: a first-order lag of tau = {ps['tau']:.3g} s"
    if name == "amplifier_bandwidth" and ps.get("f_n"):
        return (
            f"the PE sees the command through a second-order stage of natural frequency "
            f"{ps['f_n']:.3g} Hz, damping ratio {ps['zeta']:.2g}"
        )
    if name == "amplifier_bandwidth" and ps.get("tau"):
        return f"the PE sees the command through a lag of tau = {ps['tau']:.3g} s"
    return ""


def verdict(d) -> str:
    """A few sentences a person understands."""
    nm = lambda x: f"{x * 1e9:.3g} nm"  # noqa: E731
    lines = []
    b, f = d.baseline, d.final
    if "quasi_static" in d.rig.values():
        lines.append(
            "The fixed-body records are slow against the PE's mode: simulated "
            "quasi-statically (x_p = d33 V - h, no inertia)."
        )
    lines.append(
        f"The paper's model fits with an RMS error of {nm(b.rmse_total)} "
        f"(noise floor {nm(d.noise)}, {_rho(b, d.noise):.1f}x)."
    )
    if not d.detected and not d.unmodelled:
        lines.append("It explains the recordings to within the noise: no missing physics detected.")
        return "\n".join(lines)
    loc = d.location.headline()
    tr = trend_phrases(d.location)
    lines.append(loc[0].upper() + loc[1:] + ("; " + "; ".join(tr[:3]) if tr else "") + ".")
    for st in d.detected:
        ps = effect_params(d.final, st.effect)
        shown = [k for k in ps if k not in ("tau", "k_t")] or list(ps)
        pp = ", ".join(_fmt_param(d.final, st.effect, k, ps[k]) for k in shown if ps[k] is not None)
        phys = _physics(st.effect, ps)
        lines.append(
            f"Explained by {st.effect.replace('_', ' ')} ({pp}; delta BIC {st.delta_bic:.0f})"
            + (f": {phys}." if phys else ".")
        )
        for alt, dbic in st.alternatives:
            lines.append(
                f"  Hardly told apart from {alt.replace('_', ' ')} (delta BIC {dbic:.0f} "
                f"refitted the same round): these records cannot separate the two."
            )
    if d.detected:
        lines.append(
            f"RMS error {nm(b.rmse_total)} -> {nm(f.rmse_total)}"
            + (" (the noise floor)." if f.rmse_total <= 1.15 * d.noise else ".")
        )
    if d.validate and d.validate["baseline"] is not None and d.validate["final"] is not None:
        lines.append(
            f"Held-out error (the validate samples, never fitted): "
            f"{nm(d.validate['baseline'])} -> {nm(d.validate['final'])}."
        )
    if d.unmodelled:
        named = {st.effect for st in d.detected}
        rej = ", ".join(sorted({st.effect for st in d.steps if st.effect not in named}))
        lines.append(
            "A significant residual remains that no effect of the library explains "
            f"({_rho(f, d.noise):.1f}x the noise)"
            + (f"; tried and rejected: {rej}" if rej else "")
            + ". Physics outside the library is missing (see `unmodelled`)."
        )
        if d.learned:
            from ..neural import verdict_line

            lines.append(verdict_line(d.learned))
    return "\n".join(lines)


#: the file names of :func:`plot`'s figures, as ``idm diagnose --plots DIR`` writes them
PLOT_FILES = ("fits_and_residuals.png", "location_and_spectrum.png")


def plot(d) -> dict:
    """Before/after fits, residuals, where the residual lives, its spectrum.

    Returns ``{file name: matplotlib.figure.Figure}`` (the names of :data:`PLOT_FILES`);
    the figures are not registered with pyplot: save them with ``fig.savefig(path)``.
    """
    import numpy as np
    from matplotlib.figure import Figure

    from ._validate import validation_errors

    figs = {}
    recs = d.case.recordings
    nr = len(recs)
    fig = Figure(figsize=(12, 2.6 * nr), layout="tight")
    axes = fig.subplots(nr, 2, squeeze=False)
    slow = max(float(r.t[-1] - r.t[0]) for r in recs) > 1.0  # seconds, not ms
    unit, scale = ("s", 1.0) if slow else ("ms", 1e3)
    models = [("paper's model", d.baseline, "-")]
    if d.final is not d.baseline:
        models.append(("final model", d.final, "--"))
    held = {name: validation_errors(res.model, recs) or {} for name, res, _ in models}
    for i, rec in enumerate(recs):
        t = (rec.t - rec.t[0]) * scale
        seen = rec.fit_weights() > 0
        ax = axes[i, 0]
        ax.plot(t, rec.x * 1e6, ".", ms=1.5, color="0.5", label="measured")
        for name, res, ls in models:
            ax.plot(t[seen], res.predictions[rec.name][seen] * 1e6, lw=1, ls=ls, label=name)
        ax.set_ylabel("x [um]")
        ax.set_title(f"{rec.name} ({rec.experiment})", fontsize=9)
        ax.legend(fontsize=7, loc="best")
        ax = axes[i, 1]
        for j, (name, res, _) in enumerate(models):
            r = np.where(seen, res.residuals[rec.name], np.nan)
            ax.plot(t, r * 1e9, lw=0.7, color=f"C{j}", label=f"{name} (fitted)")
            if rec.name in held[name]:  # the samples no fit saw
                m = rec.validate_mask()
                ax.plot(
                    t[m],
                    held[name][rec.name] * 1e9,
                    lw=0.7,
                    color=f"C{j}",
                    alpha=0.45,
                    label=f"{name} (held out)",
                )
        ax.axhspan(-d.noise * 1e9, d.noise * 1e9, color="0.85", label="noise floor")
        ax.set_ylabel("residual [nm]")
        ax.legend(fontsize=7, loc="best")
    for ax in axes[-1]:
        ax.set_xlabel(f"t [{unit}] from the record's start")
    figs[PLOT_FILES[0]] = fig

    fig = Figure(figsize=(12, 3.6), layout="tight")
    a1, a2 = fig.subplots(1, 2)
    ent = d.location.located[:12]
    a1.barh(
        [f"{e['recording']}\n{e['phase']}" for e in ent][::-1],
        [100 * e["share"] for e in ent][::-1],
    )
    a1.set_xlabel("share of residual energy [%]")
    a1.tick_params(axis="y", labelsize=6)
    a1.set_title("where the paper's model misses")
    for name, sp in d.location.spectrum.items():
        a2.semilogy(sp["freqs"] / 1e3, sp["power"] + 1e-40, lw=0.7, label=name)
    a2.set_xlabel("frequency [kHz]")
    a2.set_ylabel("residual power")
    a2.legend(fontsize=6)
    a2.set_title("residual spectrum (paper's model)")
    figs[PLOT_FILES[1]] = fig
    return figs
