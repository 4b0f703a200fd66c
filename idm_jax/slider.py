"""The spring–slider experiment: the package's friction law on a classic stick-slip rig.

A slider of mass `m_slider` on a track, pulled through a spring of stiffness
`k_spring` whose far end moves at `v_drive`; the record is the spring's force. The
model (:mod:`idm_jax._slider_model`) is the IDM's Leuven/LuGre friction law; the
candidate extensions are the growth of static friction with the time the contact
spends at rest (rate-and-state aging) and a friction level that grows with the
logarithm of the sliding rate (creep before slip). Fits predict a record slip by slip
(:mod:`idm_jax._slider_events`), so an error in one slip's timing does not carry over
into every later one.

::

    from idm_jax import io, slider
    case = io.read_case("data/real/paper_friction_stickslip_enslyon")
    report = slider.diagnose(case)          # the diagnosis report (a dict)
    runs = slider.runs_from_case(case)
    fit = slider.fit_friction(runs)         # LuGre: mu_s, mu_k, v_s, sigma0, sigma1, sigma2
"""

from __future__ import annotations

import math

import numpy as np

from ._io_base import G
from ._slider_events import phases
from ._slider_fit import (
    AGING,
    CREEP,
    LUGRE,
    SliderFit,
    SliderRun,
    first_guess,
    fit_friction,
    half_critical,
    predict_rmse,
)
from ._slider_model import (
    SLIDER_FRICTION,
    THETA_C,
    SliderFriction,
    SliderRig,
    at_rest,
    spring_force,
)
from .fit._specs import FitError

#: An extension is named when it lowers the BIC by more than this ...
DELTA_BIC = -10.0
#: ... and removes at least this share of the baseline's residual variance above the
#: noise, and does not predict the held-out records worse than the baseline
PRACTICAL_SHARE = 0.1
#: The residual counts as explained when its RMSE is within this factor of the noise.
#: A slip-by-slip prediction carries the error of each segment's start state and the
#: slow part of the noise, which the noise estimate (straight lines over 20 ms) does
#: not hold: on the independent control (scripts/slider_exam.py, white + 1/f noise,
#: no missing physics) the residual is 2.1x that estimate.
NOISE_FACTOR = 2.5


def runs_from_case(case) -> list[SliderRun]:
    """The :class:`SliderRun` of every spring_slider recording of a case."""
    out = []
    for r in case.recordings:
        if r.experiment != "spring_slider":
            raise FitError(f"{r.name}: not a spring_slider recording ({r.experiment})")
        p = {**case.parameters, **r.parameters}
        m = float(p["m_slider"])
        t, F = r.t, r.F
        w = r.fit_weights() if r.role == "fit" else None
        if w is not None and r.fit_window is not None:
            t, F = t[w > 0], F[w > 0]
        out.append(
            SliderRun(
                name=r.name,
                t=np.asarray(t, dtype=float),
                F=np.asarray(F, dtype=float),
                m=m,
                N=float(p.get("N", m * G)),
                k=float(p["k_spring"]),
                v_d=float(p["v_drive"]),
                role=r.role,
            )
        )
    return out


def _starts(runs):
    m = float(np.median([r.m for r in runs]))
    return [
        {"sigma0": s0, "v_s": vs, "sigma1": half_critical(s0, m)}
        for s0 in (1e4, 1e5, 1e6)
        for vs in (1e-4, 1e-3, 1e-2)
    ]


def _located(fit: SliderFit, runs) -> list[dict]:
    rows, total = [], 0.0
    for r in runs:
        res = fit.residuals.get(r.name)
        if res is None:
            continue
        e = np.nan_to_num(res) ** 2
        slip = phases(len(r.t), r.slips)[: e.size]
        for phase, mask in (("stick", ~slip), ("slip", slip)):
            if mask.any():
                idx = np.flatnonzero(mask)
                rows.append(
                    {
                        "recording": r.name,
                        "phase": phase,
                        "t_start": float(r.t[idx[0]]),
                        "t_end": float(r.t[idx[-1]]),
                        "energy": float(e[mask].sum()),
                    }
                )
                total += float(e[mask].sum())
    for row in rows:
        row["share"] = row.pop("energy") / total if total > 0 else 0.0
    return sorted(rows, key=lambda d: -d["share"])


def _summary(fit: SliderFit, held) -> dict:
    val = predict_rmse(fit.friction, held)[1] if held else None
    return {
        "rmse": fit.rmse_total,
        "validate_rmse": val,
        "params": fit.values,
        "stderr": fit.stderr,
        "rmse_per_recording": fit.rmse,
        "bic": fit.bic,
        "converged": fit.converged,
        "warnings": fit.warnings,
    }


def _aging_verdict(v: dict) -> str:
    return (
        f"static friction grows with the time at rest: mu_s + {v['b']:.3g} "
        f"ln(1 + age / {THETA_C:g} s), renewed over a slip of {v['D_c']:.3g} m"
    )


def _creep_verdict(v: dict) -> str:
    return (
        f"the contact creeps before it slips: the friction level grows by {v['a']:.3g} N "
        f"per e-fold of the sliding rate above {v['v_c']:.3g} m/s"
    )


#: The candidate extensions: name -> (constants, their start values screened, the
#: verdict's sentence from the fitted constants)
CANDIDATES = {
    "friction_aging": (
        AGING,
        [{"b": b, "D_c": dc} for b in (0.003, 0.01, 0.03) for dc in (1e-6, 1e-5, 1e-4)],
        _aging_verdict,
    ),
    "creep_before_slip": (
        CREEP,
        [{"a": a, "v_c": vc} for a in (0.001, 0.003, 0.01) for vc in (1e-7, 1e-6, 1e-5)],
        _creep_verdict,
    ),
}


def diagnose(case, *, max_steps: int = 40, progress=None) -> dict:
    """Fit the LuGre law to a spring_slider case, try its extensions, and report.

    The baseline fits mu_s, mu_k, v_s, sigma0, sigma1, sigma2 on the recordings of role
    ``fit`` (multi-start: screened on a grid of sigma0 and v_s, the best refined);
    recordings of role ``validate`` are predicted only. Each of :data:`CANDIDATES`
    (aging: b, D_c; creep: a, v_c) is fitted with the baseline's constants free too, and
    named when it lowers the BIC by more than 10, removes at least 10 % of the residual
    variance above the noise, and predicts the held-out records no worse than the
    baseline; of several, the one with the lowest BIC. Returns the diagnosis report
    (keys as ``idm diagnose``'s, forces in newtons).
    """
    say = progress or (lambda msg: None)
    runs = runs_from_case(case)
    fit_runs = [r for r in runs if r.role == "fit"]
    held = [r for r in runs if r.role == "validate"]
    noise = {r.name: r.noise for r in runs}
    n2 = float(np.mean([r.noise**2 for r in fit_runs]))
    guess = first_guess(fit_runs)
    say("baseline: LuGre, screened over sigma0 and v_s")
    base = fit_friction(fit_runs, LUGRE, guess, _starts(fit_runs), max_steps=max_steps)
    baseline = _summary(base, held)
    excess = max(base.rmse_total**2 - n2, 0.0)
    fits = {"LuGre": base}
    summaries = {}
    rows = []
    for name, (names, starts, _) in CANDIDATES.items():
        say(f"baseline RMSE {base.rmse_total:.3g} N; trying {name}")
        mid = len(starts) // 2  # the start point; the others are screened beside it
        start = base.friction.replace(**starts[mid])
        others = starts[:mid] + starts[mid + 1 :]
        ext = fit_friction(fit_runs, LUGRE + names, start, others, max_steps=max_steps)
        fits[name] = ext
        summ = summaries[name] = _summary(ext, held)
        gain = (base.rmse_total**2 - ext.rmse_total**2) / excess if excess > 0 else 0.0
        dbic = ext.bic - base.bic
        held_ok = summ["validate_rmse"] <= baseline["validate_rmse"] if held else True
        rows.append(
            {
                "effect": name,
                "params": {k: ext.values[k] for k in names},
                "stderr": {k: ext.stderr[k] for k in names},
                "delta_bic": dbic,
                "share_removed": gain,
                "rmse": ext.rmse_total,
                "validate_rmse": summ["validate_rmse"],
                "named": bool(dbic < DELTA_BIC and gain >= PRACTICAL_SHARE and held_ok),
            }
        )
    passing = sorted((r for r in rows if r["named"]), key=lambda r: r["delta_bic"])
    for r in rows:  # only the best of those that pass is named
        r["named"] = bool(passing) and r is passing[0]
    best = passing[0] if passing else None
    final = fits[best["effect"]] if best else base
    chosen = summaries[best["effect"]] if best else baseline
    detected = [{k: v for k, v in best.items() if k != "named"}] if best else []
    noise_rms = math.sqrt(n2)
    unmodelled = final.rmse_total > NOISE_FACTOR * noise_rms
    verdict = (
        CANDIDATES[best["effect"]][2](best["params"])
        if best
        else "the LuGre law explains the slips as well as any of its extensions does"
    )
    located = _located(base, fit_runs)
    if unmodelled:
        stick = sum(row["share"] for row in located if row["phase"] == "stick")
        verdict += (
            f"; a residual of {final.rmse_total / noise_rms:.1f}x the force noise remains "
            f"that no extension explains, {100 * stick:.0f} % of it in the stick phases"
            + (
                " (the loading before a slip is not the ramp of a stuck contact)"
                if stick > 0.5
                else " (the slips themselves)"
            )
        )
    for label, fit_ in fits.items():
        if fit_.values["mu_k"] > fit_.values["mu_s"]:
            fit_.warnings.append(
                f"the {label} fit ends with mu_k > mu_s (no stick-slip law): the "
                f"slip-by-slip residual prefers a contact that never releases to "
                f"mistimed slips; its constants are not the device's"
            )
    return {
        "experiment": "spring_slider",
        "baseline": baseline,
        "located": located,
        "detected": detected,
        "candidates": rows,
        "unmodelled": bool(unmodelled),
        "final": chosen,
        "noise": noise,
        "verdict": verdict,
        "initial_state": (
            "each slip is predicted from the middle of the stick phase before it, the "
            "slider at rest with its bristle carrying the measured force and its contact "
            "as old as the time since the last slip ended; a record without slips starts "
            "in steady sliding, its first 0.05 s not weighed"
        ),
        "preprocessing": "the force is passed through a 9-sample running median (spikes)",
    }


def plot(case, report: dict):
    """A figure: every recording's force (grey) and the final model's slip-by-slip
    prediction (red; dashed for held-out records), the first second of each."""
    import jax.numpy as jnp
    from matplotlib.figure import Figure

    from ._slider_fit import build

    runs = runs_from_case(case)
    fr = first_guess([r for r in runs if r.role == "fit"]).replace(**report["final"]["params"])
    fig = Figure(figsize=(9, 1.8 * len(runs)), layout="tight")
    axes = fig.subplots(len(runs), 1, squeeze=False)
    for ax, r in zip(axes[:, 0], runs):
        prob, _ = build([r], (), fr)
        ((F, _ok),) = prob.predict(jnp.zeros(0))
        d = prob.runs[0]
        end = r.t[0] + 1.0
        ax.plot(r.t[r.t < end], r.F[r.t < end], color="0.6", lw=0.6)
        for i in range(F.shape[0]):
            ts, Fi = np.asarray(d.ts[i]), np.asarray(F[i])
            sel = ts < end
            ax.plot(ts[sel], Fi[sel], "r--" if r.role == "validate" else "r-", lw=0.8)
        ax.set_ylabel(f"{r.name}\nF [N]", fontsize=7)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(report["verdict"][:110], fontsize=8)
    return fig


def simulate(friction: SliderFriction, rig: SliderRig, t, F0: float, age: float = 0.0):
    """The spring force [N] at times `t` of a slider starting at rest under `F0` [N]."""
    import jax.numpy as jnp

    y0 = at_rest(jnp.asarray(F0, dtype=float), age, rig, friction)
    F, ok = spring_force(friction, rig, y0, jnp.asarray(t, dtype=float))
    if not bool(ok):
        raise FitError("the spring-slider solve failed: check the friction constants")
    return np.asarray(F)


__all__ = [
    "AGING",
    "CANDIDATES",
    "CREEP",
    "LUGRE",
    "SLIDER_FRICTION",
    "SliderFit",
    "SliderFriction",
    "SliderRig",
    "SliderRun",
    "at_rest",
    "diagnose",
    "fit_friction",
    "first_guess",
    "plot",
    "predict_rmse",
    "runs_from_case",
    "simulate",
    "spring_force",
]
