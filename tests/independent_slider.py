r"""Spring–slider force records that idm_jax did not make.

Written from the physics alone, sharing no code with ``idm_jax``: a slider of mass `m`
pulled through a spring `k` whose end moves at `v_d`, on an elasto-plastic contact
described by its natural frequency and damping ratio (not by a bristle stiffness and
damping), with kinetic and static levels in newtons, an exponential Stribeck decay of
its own width, and — when asked — static friction that strengthens with the contact's
age as a power law (the library's aging law is logarithmic):

$$\dot\phi = 1 - \frac{|v|\phi}{L},\qquad
  F_{st}(\phi) = F_{st,0} + \frac{B}{q}\Big(\big(1 + \phi/\phi_0\big)^{q} - 1\Big),
  \quad q = 0.2 .$$

Integrated continuously from rest by scipy's LSODA over the whole record (no
segmenting), sampled at `fs`; the sensor adds white noise, a 1/f component, rare
impulsive spikes and a quantisation step.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

G = 9.81


def contact(m, F_kin, F_st0, v_str, f_contact, zeta, B=0.0, L=1e-5, phi0=1e-3):
    """The contact's constants as a dict (f_contact [Hz], zeta [-], forces [N])."""
    kc = m * (2 * math.pi * f_contact) ** 2
    return dict(
        m=m,
        F_kin=F_kin,
        F_st0=F_st0,
        v_str=v_str,
        kc=kc,
        cc=2 * zeta * math.sqrt(kc * m),
        B=B,
        L=L,
        phi0=phi0,
    )


def _rhs(t, y, c, k, v_d):
    s, v, d, phi = y  # spring stretch, slider velocity, contact deflection, contact age
    q = 0.2
    F_st = c["F_st0"] + c["B"] / q * ((1.0 + max(phi, 0.0) / c["phi0"]) ** q - 1.0)
    level = c["F_kin"] + (F_st - c["F_kin"]) * math.exp(-((v / c["v_str"]) ** 2))
    ddot = v - abs(v) * c["kc"] * d / level
    F = c["kc"] * d + c["cc"] * ddot
    dphi = 1.0 - abs(v) * phi / c["L"]
    return [v_d - v, (k * s - F) / c["m"], ddot, dphi]


def force_record(c, k, v_d, duration, fs=2000.0, F0=None, seed=0, noise=3e-4):
    """``(t, F_measured, F_true)``: the spring force [N] of a slider started at rest."""
    F0 = 0.5 * c["F_kin"] if F0 is None else F0
    t = np.arange(int(duration * fs)) / fs
    y0 = [F0 / k, 0.0, F0 / c["kc"], 1.0]
    sol = solve_ivp(
        _rhs,
        (0.0, t[-1]),
        y0,
        t_eval=t,
        args=(c, k, v_d),
        method="LSODA",
        rtol=1e-9,
        atol=[1e-12, 1e-10, 1e-14, 1e-9],
        max_step=2e-4,
    )
    assert sol.success, sol.message
    F = k * sol.y[0]
    rng = np.random.default_rng(seed)
    white = noise * rng.standard_normal(t.size)
    f = np.fft.rfftfreq(t.size, 1 / fs)
    spec = rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)
    spec[1:] /= np.sqrt(f[1:])
    spec[0] = 0.0
    pink = np.fft.irfft(spec, t.size)
    pink *= 0.5 * noise / np.std(pink)
    spikes = np.zeros(t.size)
    hit = rng.random(t.size) < 2e-3
    spikes[hit] = 20 * noise * rng.standard_normal(int(hit.sum()))
    Fm = np.round((F + white + pink + spikes) / 1e-5) * 1e-5
    return t, Fm, F


def write_case(folder, c, runs, N, duration, seed=0, noise=3e-4, validate=()):
    """A spring_slider case folder: one record per ``(k, v_d)`` in `runs`; the indices
    in `validate` get ``role: validate``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    items = []
    for i, (k, v_d) in enumerate(runs):
        t, Fm, _ = force_record(c, k, v_d, duration, seed=seed + i, noise=noise)
        name = f"run{i}_k{k:g}_v{v_d * 1e6:g}.csv"
        with open(folder / name, "w") as fh:
            fh.write("# an independent spring-slider simulation (tests/independent_slider.py)\n")
            fh.write("t,F\n")
            for a, b in zip(t, Fm):
                fh.write(f"{float(a)!r},{float(b)!r}\n")
        item = {
            "file": name,
            "experiment": "spring_slider",
            "parameters": {"k_spring": k, "v_drive": v_d},
        }
        if i in validate:
            item["role"] = "validate"
        items.append(item)
    meta = {
        "description": "independent spring-slider",
        "parameters": {"m_slider": c["m"], "N": N},
        "recordings": items,
    }
    (folder / "case.json").write_text(json.dumps(meta, indent=1))
    return folder
