r"""Locate: where the residual of a fit lives.

Every sample of a recording gets two labels:

- the *drive phase*, from the commanded voltage: ``rapid_extension`` / ``slow_contraction``
  (a forward drive), ``slow_extension`` / ``rapid_contraction`` (a backward drive), and
  ``reversal`` within 4 % of a period of a voltage extremum, where the PE turns round;
- the *motion* of the main body in a stepping run, from the fitted model's velocity:
  ``slip`` when it slides faster than 0.2 mm/s, ``stick`` otherwise (a fixed-body run
  has no motion label).

:func:`locate` returns the residual energy per (recording, label) as the report's
`located` list — two views of the case's residual energy: the drive-phase entries sum
to one over the case; the stick/slip entries cover only the stepping runs and sum to
their share (a fixed-body run has no motion label) — plus
trends (growth with time and position, dependence on amplitude and frequency) and the
residual's spectrum, for the verdict and the plots.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..io import Recording

REVERSAL_WINDOW = 0.04  # fraction of a period either side of a voltage extremum
SLIP_VELOCITY = 2e-4  # [m/s]
DRIVE_LABELS = (
    "rapid_extension",
    "slow_contraction",
    "slow_extension",
    "rapid_contraction",
    "reversal",
)
MOTION_LABELS = ("stick", "slip")


from ..fit._stats import noise_floor  # noqa: E402  (one noise estimator for the package)


def drive_labels(rec: Recording) -> np.ndarray:
    """Drive-phase label of every sample (see the module docstring)."""
    t = rec.t - rec.t[0]
    T = rec.period()
    if rec.drive:
        w = rec.waveform()
        V = np.asarray(w.voltage(t))
        Vd = np.asarray(w.voltage(t + 1e-7))
        dV = (Vd - V) / 1e-7
    else:
        V = np.asarray(rec.V)
        dV = np.gradient(V, t)
    rate = np.abs(dV)
    moving = rate > 1e-3 * max(rate.max(), 1e-30)
    thr = 0.5 * (np.median(rate[moving]) + np.quantile(rate[moving], 0.95)) if moving.any() else 0
    if rec.drive:  # exact: the rapid segment lasts t_r
        t_r = float(rec.drive.get("t_r", 5e-4))
        phi = np.mod(t, T)
        fwd = rec.drive.get("direction", "forward") == "forward"
        rapid = phi < t_r if fwd else phi >= T - t_r
    else:
        rapid = rate > thr
    lab = np.where(
        rapid,
        np.where(dV >= 0, "rapid_extension", "rapid_contraction"),
        np.where(dV >= 0, "slow_extension", "slow_contraction"),
    ).astype(object)
    # voltage extrema: sign changes of dV (ignoring flat parts)
    s = np.sign(np.where(moving, dV, 0.0))
    nz = np.flatnonzero(s)
    ext = [t[nz[i + 1]] for i in range(nz.size - 1) if s[nz[i]] != s[nz[i + 1]]]
    if T > 0 and ext:
        ext = np.asarray(ext)
        dist = np.min(np.abs(t[:, None] - ext[None, :]), axis=1)
        lab[dist < REVERSAL_WINDOW * T] = "reversal"
    return lab


def motion_labels(rec: Recording, prediction) -> np.ndarray | None:
    """stick / slip of every sample from the fitted model's velocity (stepping only)."""
    if rec.experiment != "stepping":
        return None
    v = np.gradient(np.asarray(prediction), rec.t)
    return np.where(np.abs(v) > SLIP_VELOCITY, "slip", "stick").astype(object)


@dataclasses.dataclass
class Location:
    """Where a fit's residual lives (see :func:`locate`)."""

    located: list[dict]  # the report's entries
    by_recording: dict[str, float]  # share of residual energy per recording
    trends: dict[str, dict]  # per recording: growth with time / position
    spectrum: dict[str, dict]  # per recording: dominant frequency and its harmonic
    amplitude_frequency: list[dict]  # rms per recording with its V_max and frequency
    noise: float

    def headline(self) -> str:
        if not self.located:
            return "no concentration of the residual"
        top = self.located[0]
        pct = 100 * top["share"]
        return (
            f"residual concentrated in the {top['phase'].replace('_', ' ')} phase of "
            f"{top['recording']} ({pct:.0f} % of its energy in the case)"
        )


def _window(phi, e, T):
    """The part of the period [s] holding the central 90 % of energy e at phases phi."""
    if e.sum() <= 0:
        return 0.0, float(T)
    o = np.argsort(phi)
    c = np.cumsum(e[o]) / e.sum()
    lo = phi[o][np.searchsorted(c, 0.05)]
    hi = phi[o][min(np.searchsorted(c, 0.95), o.size - 1)]
    return float(lo), float(hi)


def locate(
    recordings,
    residuals: dict,
    predictions: dict,
    noise: float | None = None,
    min_share: float = 0.03,
) -> Location:
    """Residual energy by recording and phase, trends and spectrum (module docstring).

    `residuals` and `predictions` map recording names to arrays (a FitResult's).
    """
    res = {r.name: np.asarray(residuals[r.name]) for r in recordings}
    total = sum(float(np.sum(v**2)) for v in res.values()) or 1.0
    noise = noise_floor(list(res.values())) if noise is None else noise
    drive_entries, motion_entries = [], []
    by_rec, trends, spectrum, ampfreq = {}, {}, {}, []
    for rec in recordings:
        r = res[rec.name]
        e = r**2
        t = rec.t - rec.t[0]
        T = rec.period()
        phi = np.mod(t, T) if T > 0 else t
        by_rec[rec.name] = float(e.sum() / total)
        for labels, out in (
            (drive_labels(rec), drive_entries),
            (motion_labels(rec, predictions[rec.name]), motion_entries),
        ):
            if labels is None:
                continue
            for lab in np.unique(labels):
                m = labels == lab
                share = float(e[m].sum() / total)
                t0, t1 = _window(phi[m], e[m], T)
                out.append(
                    {
                        "recording": rec.name,
                        "phase": str(lab),
                        "t_start": t0,
                        "t_end": t1,
                        "share": share,
                    }
                )
        # trends: rms per cycle against time, correlation of r^2 with |position|
        ncyc = max(int(round(t[-1] / T)), 1) if T > 0 else 1
        k = np.minimum((t / T).astype(int), ncyc - 1) if T > 0 else np.zeros(t.size, int)
        rms_c = np.array(
            [np.sqrt(np.mean(e[k == j])) if np.any(k == j) else np.nan for j in range(ncyc)]
        )
        growth = (
            float(
                np.nanmean(rms_c[-max(ncyc // 3, 1) :])
                / max(np.nanmean(rms_c[: max(ncyc // 3, 1)]), 1e-30)
            )
            if ncyc >= 2
            else 1.0
        )
        x = np.asarray(predictions[rec.name])
        if np.ptp(x) > 0 and np.ptp(e) > 0:
            cpos = float(np.corrcoef(np.abs(x - x[0]), e)[0, 1])
        else:
            cpos = 0.0
        trends[rec.name] = {
            "rms_per_cycle": rms_c.tolist(),
            "growth_last_over_first": growth,
            "corr_energy_position": cpos,
        }
        # spectrum of the residual (mean removed), dominant line
        rr = r - r.mean()
        if rr.size >= 8:
            F = np.abs(np.fft.rfft(rr * np.hanning(rr.size))) ** 2
            f = np.fft.rfftfreq(rr.size, rec.dt)
            j = 1 + int(np.argmax(F[1:])) if F.size > 1 else 0
            spectrum[rec.name] = {
                "f_peak": float(f[j]),
                "harmonic": float(f[j] * T) if T > 0 else float("nan"),
                "freqs": f,
                "power": F,
            }
        V_max = float(rec.drive.get("V_max", np.ptp(rec.V))) if rec.drive else float(np.ptp(rec.V))
        ampfreq.append(
            {
                "recording": rec.name,
                "experiment": rec.experiment,
                "V_max": V_max,
                "frequency": 1.0 / T if T > 0 else float("nan"),
                "direction": (rec.drive or {}).get("direction", "unknown"),
                "rmse": float(np.sqrt(np.mean(e))),
            }
        )
    entries = sorted(drive_entries, key=lambda d: -d["share"])
    entries = [d for d in entries if d["share"] >= min_share]
    mot = sorted(motion_entries, key=lambda d: -d["share"])
    entries += [d for d in mot if d["share"] >= min_share]
    return Location(
        located=entries,
        by_recording=by_rec,
        trends=trends,
        spectrum=spectrum,
        amplitude_frequency=ampfreq,
        noise=float(noise),
    )


def trend_phrases(loc: Location) -> list[str]:
    """Short human phrases for the trends that stand out."""
    out = []
    for name, tr in loc.trends.items():
        g = tr["growth_last_over_first"]
        if g > 1.5:
            out.append(f"grows with time in {name} (x{g:.1f} from first to last cycles)")
        if tr["corr_energy_position"] > 0.5:
            out.append(f"grows with position in {name}")
    af = [a for a in loc.amplitude_frequency if a["experiment"] == "stepping"]
    if len(af) >= 2:
        j = int(np.argmax([a["rmse"] for a in af]))
        a = af[j]
        if a["rmse"] > 1.5 * np.median([b["rmse"] for b in af]):
            out.append(
                f"largest at {a['V_max']:.0f} V, {a['frequency']:.0f} Hz, "
                f"{a['direction']} ({a['recording']})"
            )
    for name, sp in loc.spectrum.items():
        h = sp["harmonic"]
        if np.isfinite(h) and h >= 0.5:
            out.append(
                f"spectrum of {name} peaks at {sp['f_peak']:.0f} Hz ({h:.1f}x the drive frequency)"
            )
            break
    return out
