r"""Describe a learned term so that the verdict reads like physics.

Along the fitted model's trajectories (training and held-out recordings):

- **sensitivity**: the share of the term's variation due to each input,
  $s_i \propto \langle (\partial f/\partial u_i\ \sigma_i)^2 \rangle$ ($\sigma_i$ the input's
  spread), summing to one;
- **periodicity**: the spectrum of $f(t)$ along the first training recording; the term is
  *periodic* when at least 60 % of its (detrended) power sits on harmonics of the drive
  frequency, and `frequency_hz` is the strongest line;
- **amplitude**: RMS and peak of $f$ (N for a force, m for a stroke or a sensor error);
- **symbolic fit**: sequentially thresholded least squares (STLSQ, as in SINDy) of $f$
  over a small library (constant, each input, $v\lvert v\rvert$, $\mathrm{sign}\,v$,
  $\lvert v\rvert$, $\mathrm{sign}\,\delta$, slow time $t$, $t\,V$, and sin/cos of time at a
  detected frequency that is *not* a drive harmonic — drive-periodic behaviour is carried
  by the states already); the sparsest model within 5 % of the full library's $R^2$ is kept;
- **dependence**: the kind of input (velocity, position, time_drift, voltage,
  voltage_rate, hysteresis, periodic_time) whose terms carry most of the symbolic fit's
  variance (the largest sensitivity share when the symbolic fit explains < 50 %).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from .._simulate import simulate
from ._symbolic import _fmt, expression, library_columns
from ._term import INPUT_KIND, OUT_UNITS, bounded_rate, input_columns

PLACEMENT_PHRASE = {
    "main_force": "a force on the main body",
    "weight_force": "a force in the weight's mount",
    "stroke": "an extra stroke of the PE",
    "measurement": "an error of the displacement sensor",
}
TERM_KIND = {
    "1": "constant",
    "v": "velocity",
    "v|v|": "velocity",
    "sign(v)": "velocity",
    "|v|": "velocity",
    "x1": "position",
    "x": "position",
    "delta": "position",
    "sign(delta)": "position",
    "V": "voltage",
    "dV/dt": "voltage_rate",
    "h": "hysteresis",
    "t": "time_drift",
    "t*V": "time_drift",
    "t*x": "time_drift",
    "t*x1": "time_drift",
    "sin": "periodic_time",
    "cos": "periodic_time",
}
PERIODIC_SHARE = 0.6
V_REF = 0.01  # [m/s]: "at 10 mm/s"


def term_along(fit_model, term, recordings, trajs=None):
    """(inputs U [k, n], output f [n], times t, recording index) along the trajectories
    (`trajs`: ``fit_model``'s at the recordings' samples, from
    :func:`idm_jax.neural._fit.trajectories`, if already simulated)."""
    Us, fs, ts, idx = [], [], [], []
    for j, rec in enumerate(recordings):
        w = rec.waveform()
        t = rec.t - rec.t[0]
        tr = simulate(fit_model, w, rec.cycles(), ts=t) if trajs is None else trajs[j][0]
        d = jax.vmap(w.drive)(w.tau_of_t(jnp.asarray(t)))
        rate = np.asarray(bounded_rate(d.dV, d.dt))
        # x (sensor placement): the reading before the correction (x1, for a model
        # without sensor effects)
        U = input_columns(
            term.input_names,
            t=np.asarray(tr.t),
            x1=np.asarray(tr.x1),
            v1=np.asarray(tr.v1),
            x2=np.asarray(tr.x2),
            h=np.asarray(tr.h),
            V=np.asarray(tr.V),
            rate=rate,
            d33=float(fit_model.params.d33),
            xp=np,
        )
        Us.append(U)
        fs.append(np.asarray(jax.vmap(term.value)(jnp.asarray(U.T))))
        ts.append(np.asarray(t))
        idx.append(np.full(t.size, j))
    return np.concatenate(Us, axis=1), np.concatenate(fs), np.concatenate(ts), np.concatenate(idx)


def sensitivity(term, U) -> dict[str, float]:
    """Share of the term's variation due to each input (sums to one)."""
    G = np.asarray(jax.vmap(jax.grad(term.value))(jnp.asarray(U.T)))
    s = np.mean((G * np.asarray(term.spread)[None, :]) ** 2, axis=0)
    tot = float(np.sum(s))
    return {n: (float(v) / tot if tot > 0 else 0.0) for n, v in zip(term.input_names, s)}


def spectrum(t, f, f_drive):
    """(freqs, power, periodic share on drive harmonics, strongest frequency)."""
    t = np.asarray(t)
    f = np.asarray(f)
    A = np.stack([np.ones_like(t), t], axis=1)
    fd = f - A @ np.linalg.lstsq(A, f, rcond=None)[0]
    n = t.size
    dt = float(np.median(np.diff(t)))
    P = np.abs(np.fft.rfft(fd * np.hanning(n))) ** 2
    fr = np.fft.rfftfreq(n, dt)
    P[0] = 0.0
    tot = float(P.sum())
    if tot <= 0:
        return fr, P, 0.0, math.nan
    df = fr[1] - fr[0]
    harm = np.zeros_like(P, dtype=bool)
    if f_drive and f_drive > 0:
        k = np.round(fr / f_drive)
        harm = (k >= 1) & (np.abs(fr - k * f_drive) <= 1.5 * df)
    return fr, P, float(P[harm].sum() / tot), float(fr[int(np.argmax(P))])


def stlsq(cols: dict, f, thresholds=(0.0, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5), iters=10):
    """Sequentially thresholded least squares; returns (coefs dict, R^2) of the sparsest
    model within 5 % of the full library's R^2 (coefficients in the columns' units)."""
    names = list(cols)
    X = np.stack([cols[n] for n in names], axis=1)
    sc = np.std(X, axis=0)
    sc = np.where(sc > 0, sc, 1.0)
    sc[names.index("1")] = 1.0
    Xn = X / sc
    fstd = float(np.std(f)) or 1.0
    var = float(np.var(f)) or 1.0
    results = []
    for thr in thresholds:
        keep = np.ones(len(names), dtype=bool)
        c = np.zeros(len(names))
        for _ in range(iters):
            c = np.zeros(len(names))
            if keep.any():
                c[keep] = np.linalg.lstsq(Xn[:, keep], f, rcond=None)[0]
            small = np.abs(c) < thr * fstd
            small[names.index("1")] = False  # the constant is always allowed
            new = keep & ~small
            if np.array_equal(new, keep):
                break
            keep = new
        r2 = 1.0 - float(np.mean((f - Xn @ c) ** 2)) / var
        results.append(
            (int(np.count_nonzero(c[[i for i, n in enumerate(names) if n != "1"]])), r2, c)
        )
    best_r2 = max(r for _, r, _ in results)
    ok = [res for res in results if res[1] >= best_r2 - 0.05]
    nz, r2, c = min(ok, key=lambda res: (res[0], -res[1]))
    coefs = {n: float(ci / s) for n, ci, s in zip(names, c, sc) if ci != 0.0}
    return coefs, r2


def _hint(placement, dependence, coefs, sens):
    where = PLACEMENT_PHRASE[placement]
    if dependence == "velocity":
        quad = "v|v|" in coefs and (
            abs(coefs.get("v|v|", 0)) * V_REF**2 >= abs(coefs.get("v", 0)) * V_REF
        )
        val = sum(
            coefs.get(n, 0.0) * g
            for n, g in (("v", V_REF), ("v|v|", V_REF**2), ("|v|", V_REF), ("sign(v)", 1.0))
        )
        grow = "grows with the square of its velocity" if quad else "depends on velocity"
        tail = (
            "a drag the friction model lacks?"
            if placement == "main_force"
            else "a velocity-dependent loss the model lacks?"
        )
        return f"{where} that {grow}, {_fmt(abs(val))} {OUT_UNITS[placement]} at 10 mm/s: {tail}"
    if dependence == "time_drift":
        return (
            f"{where} that drifts slowly in time (not periodic with the drive): the PE "
            f"warming up (a drift of d33), creep, or thermal expansion?"
        )
    if dependence == "position":
        if any(n.split("@")[0] in ("delta", "sign(delta)") for n in coefs) or sens.get(
            "delta", 0
        ) > sens.get("x1", 0):
            return (
                f"{where} that depends on the PE's compression (a relative position of "
                f"weight and main body): play (backlash) or a nonlinear stiffness where "
                f"the PE meets the weight?"
            )
        return f"{where} that varies with position: a force that changes along the track?"
    if dependence == "voltage":
        return f"{where} that depends on the voltage: a nonlinear stroke or an asymmetry?"
    if dependence == "voltage_rate":
        return (
            f"{where} that depends on the voltage rate: rate-dependent hysteresis or the amplifier?"
        )
    if dependence == "hysteresis":
        return f"{where} that follows the hysteresis state: a hysteresis shape Bouc-Wen lacks?"
    if dependence == "periodic_time":
        return f"{where} periodic in time, independent of the drive: a vibration or mains pick-up?"
    return f"{where}, mostly constant: an offset?"


def drive_frequency(rec):
    """The drive's fundamental [Hz]."""
    return 1.0 / rec.period()


def analyse(fit, recordings) -> dict:
    """The learned term of `fit` along `recordings`: inputs, output, sensitivities,
    spectrum, the symbolic library's columns and the sparse formula (STLSQ; for a
    refitted symbolic term, its own coefficients)."""
    term = fit.term
    U, f, t, idx = term_along(fit.model, term, recordings)
    sens = sensitivity(term, U)
    first = idx == 0
    f0 = drive_frequency(recordings[0])
    _, _, per_share, f_peak = spectrum(t[first], f[first], f0)
    periodic = per_share >= PERIODIC_SHARE
    k = round(f_peak / f0) if f0 and np.isfinite(f_peak) else 0
    harmonic = k >= 1 and abs(f_peak - k * f0) <= 0.05 * f0
    symbolic = getattr(fit, "kind", "mlp") == "symbolic"
    if symbolic:
        center = np.asarray(term.center)
        f_extra = float(term.freq) if "sin" in term.columns else None
    else:
        center = np.mean(U, axis=1)
        f_extra = None if (harmonic or not np.isfinite(f_peak) or f_peak <= 0) else f_peak
    cols = library_columns(term.input_names, U, center, np.asarray(term.spread), f_extra)
    if symbolic:
        coefs, r2 = term.coefficients(), 1.0
    else:
        coefs, r2 = stlsq({n: c for n, c in cols.items() if "@" not in n}, f)
    return {
        "U": U,
        "f": f,
        "t": t,
        "idx": idx,
        "sens": sens,
        "f0": f0,
        "periodic": bool(periodic),
        "periodic_share": float(per_share),
        "f_peak": f_peak,
        "f_extra": f_extra,
        "cols": cols,
        "terms": coefs,
        "r2": float(r2),
        "center": center,
        "col_std": {n: float(np.std(c)) for n, c in cols.items()},
    }


def describe(fit, recordings=None, *, plot_path=None, analysis=None) -> dict:
    """The report's ``learned`` section for a :class:`~idm_jax.neural.NeuralFit`.

    `recordings` (default: the fit's training and held-out recordings) are the
    trajectories along which the term is evaluated; `plot_path`, if given, is where
    the plot of the term against its main argument is written (PNG); `analysis` a
    precomputed :func:`analyse` of the same fit and recordings.
    """
    term = fit.term
    recs = list(recordings) if recordings is not None else None
    if recs is None:
        raise ValueError("describe needs the recordings the term was fitted/validated on")
    a = analyse(fit, recs) if analysis is None else analysis
    U, f, idx, sens, cols = a["U"], a["f"], a["idx"], a["sens"], a["cols"]
    coefs, r2, periodic, f_peak = a["terms"], a["r2"], a["periodic"], a["f_peak"]
    contrib = {}
    for n, c in coefs.items():
        kind = TERM_KIND[n.split("@")[0]]
        if kind == "constant":
            continue
        contrib[kind] = contrib.get(kind, 0.0) + float(np.var(c * cols[n]))
    if contrib and r2 >= 0.5:
        dependence = max(contrib, key=contrib.get)
    else:
        top = max(sens, key=sens.get)
        dependence = INPUT_KIND[top]
        if dependence == "time":
            dependence = "periodic_time" if periodic and a["f_extra"] else "time_drift"
    main = max((n for n in sens if n != "t"), key=sens.get) if dependence != "time_drift" else "t"
    learned = {
        "placement": term.placement,
        "model": getattr(fit, "kind", "mlp"),
        "inputs": {n: round(v, 4) for n, v in sens.items()},
        "periodic": bool(periodic),
        "frequency_hz": float(f_peak) if np.isfinite(f_peak) else None,
        "drive_frequency_hz": float(a["f0"]),
        "periodic_share": a["periodic_share"],
        "amplitude": float(np.sqrt(np.mean(f**2))),
        "peak": float(np.max(np.abs(f))),
        "units": OUT_UNITS[term.placement],
        "expression": expression(coefs, OUT_UNITS[term.placement]),
        "terms": coefs,
        "symbolic_r2": float(r2),
        "dependence": dependence,
        "main_argument": main,
        "rmse_train": float(fit.rmse_train),
        "rmse_heldout": float(fit.rmse_heldout),
        "verdict": _hint(term.placement, dependence, coefs, sens),
    }
    d33 = float(fit.model.params.d33)
    # a force F in the weight's mount acts between the weight and the main body, as the PE
    # does: one that does not depend on the compression is a stroke S = -F / k_p
    k_p = float(fit.model.params.k_p)
    as_stroke = term.placement == "stroke" or (
        term.placement == "weight_force"
        and not any(n.split("@")[0] in ("delta", "sign(delta)") for n in coefs)
    )
    if dependence == "time_drift" and as_stroke and "t*V" in coefs and d33:
        # a stroke c t V is d33(1 + kappa t) V with kappa = c / d33
        c = coefs["t*V"] if term.placement == "stroke" else -coefs["t*V"] / k_p
        kappa = c / d33
        if term.placement == "weight_force":
            learned["verdict"] += (
                f" A force in the mount that does not depend on the "
                f"compression is an extra stroke S = -F / k_p "
                f"({_fmt(c)} t V m)."
            )
        learned["d33_drift_per_s"] = float(kappa)
        learned["verdict"] += f" Its t V term is d33 changing by {100 * kappa * 1e-3:.3g} % per ms."
    sat = [n for n in coefs if n.split("@")[0] == "sign(delta)"]
    if dependence == "position" and term.placement == "weight_force" and len(sat) == 1:
        # a mount force c tanh(delta / w) is what a play withholds from the PE's spring,
        # k_p b tanh(delta / b): its half-width b = c / k_p (and ~ w)
        n = sat[0]
        w = (float(n.split("@")[1]) if "@" in n else 0.1) * float(
            term.spread[list(term.input_names).index("delta")]
        )
        b = abs(coefs[n]) / float(fit.model.params.k_p)
        learned["play_half_width_m"] = b
        learned["saturation_width_m"] = w
        learned["verdict"] += (
            f" Read as a play in the mount: a force {_fmt(abs(coefs[n]))} N "
            f"that saturates within {_fmt(w * 1e9)} nm of compression is "
            f"what a play of half-width {_fmt(b * 1e9)} nm withholds from "
            f"the PE's spring (c / k_p)."
        )
    if plot_path is not None:
        plot_term(U, f, idx, term, main, recs, plot_path)
        learned["plot"] = str(plot_path)
    return learned


def plot_term(U, f, idx, term, main, recs, path=None):
    """The term against its main argument, one colour per recording.

    Returns the :class:`matplotlib.figure.Figure` (not registered with pyplot); with a
    `path`, also saves it there as PNG.
    """
    from pathlib import Path

    from matplotlib.figure import Figure

    j = list(term.input_names).index(main)
    fig = Figure(figsize=(5.5, 3.6), layout="tight")
    ax = fig.subplots()
    for i, rec in enumerate(recs):
        m = idx == i
        ax.plot(U[j, m], f[m], ".", ms=2, label=rec.name)
    ax.set_xlabel(f"{main}")
    ax.set_ylabel(f"learned term [{OUT_UNITS[term.placement]}]")
    ax.set_title(f"learned {PLACEMENT_PHRASE[term.placement]}", fontsize=9)
    ax.legend(fontsize=7)
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
    return fig
