r"""Recordings of an IDM that idm_jax did not make: the exam of the identification.

Everything here is written from the model's physical description alone and shares no
code with ``idm_jax`` (no waveform, solver, noise model or file writer of it):

- the drive as a DA converter makes it: the analytic period sampled at `fs`, rounded to
  12 bits over +-200 V and *held* between samples (zero-order hold), so the PE sees a
  staircase: at every sample the voltage jumps, and the Bouc-Wen state `h` jumps with it
  (integrated along the jump in V, since the law is rate independent);
- between samples V is constant: the mechanics is integrated by scipy's DOP853 (tight
  tolerances), interval by interval, with :mod:`reference`'s right-hand sides;
- the sensor: white noise plus a 1/f (pink) component of its own strength, 10 nm
  quantisation, +-25 um clip;
- nuisance constants (`sigma1`, `v_s`, `c_p`) drawn a few tens of per cent away from the
  values that a fitting tool would assume.

:func:`write_case` writes the result as a case folder (CSV ``t,V,x`` + ``case.json``)
with the standard library only.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from reference import DEFAULTS, rhs_fixed, rhs_stepping
from scipy.integrate import solve_ivp

V_RANGE = 200.0
DA_BITS = 12
QUANTUM = 10e-9
SENSOR_RANGE = 25e-6


# --- the drive --------------------------------------------------------------------------


def period_voltage(phase, shape, direction, V_max, T, t_r):
    """V at times `phase` in [0, T) of one period (ellipse or triangle, either way)."""
    phase = np.asarray(phase, dtype=float)
    a = T - t_r

    def fall(u):  # from V_max at u = 0 to 0 at u = a
        s = np.clip(u / a, 0.0, 1.0)
        return V_max * (np.sqrt(1.0 - s * s) if shape == "ellipse" else 1.0 - s)

    if direction == "forward":
        return np.where(phase < t_r, V_max * phase / t_r, fall(phase - t_r))
    # backward: the voltage mirror of the forward drive, shifted to start at 0 V
    return np.where(phase < a, V_max - fall(phase), V_max * (1.0 - (phase - a) / t_r))


def command(shape, direction, V_max, cycles, fs, T=3e-3, t_r=5e-4):
    """Sample times and the 12-bit command the DA converter holds between them."""
    n = int(math.floor(cycles * T * fs + 1e-9)) + 1
    t = np.arange(n) / fs
    V = period_voltage(np.mod(t, T), shape, direction, V_max, T, t_r)
    V[-1] = period_voltage(np.array([0.0]), shape, direction, V_max, T, t_r)[0]
    return t, quantise(V)


def quantise(V):
    """What the 12-bit DA converter outputs for the command `V` [V]."""
    lsb = 2 * V_RANGE / 2**DA_BITS
    return np.clip(np.round(np.asarray(V, dtype=float) / lsb) * lsb, -V_RANGE, V_RANGE - lsb)


def play(voltage, cycles, fs, P, experiment="stepping", T=3e-3):
    """The clean response to any drive `voltage` (times [s] -> volts) as the DA
    converter plays it: sampled at `fs`, 12 bits, held. Returns ``(t, V, x)``."""
    n = int(math.floor(cycles * T * fs + 1e-9)) + 1
    t = np.arange(n) / fs
    V = quantise(voltage(t))
    return t, V, respond(t, V, experiment, P)


def step_per_cycle(t, x, T=3e-3, skip=None):
    """Mean advance of x per period over the cycles after `skip` (default: the last half)."""
    cycles = int(round(t[-1] / T))
    skip = cycles - max(1, cycles // 2) if skip is None else skip
    xk = np.interp(np.arange(cycles + 1) * T, t, x)
    return float((xk[cycles] - xk[skip]) / (cycles - skip))


def _bouc_wen_jump(h, V0, V1, P, substeps=8):
    """h after V jumps from V0 to V1: dh/dV = alpha d33 - beta sgn(dV) h - gamma |h|."""
    dV = V1 - V0
    if dV == 0.0:
        return h
    sg = math.copysign(1.0, dV)

    def f(hh):
        return P["alpha"] * P["d33"] - P["beta"] * sg * hh - P["gamma"] * abs(hh)

    step = dV / substeps
    for _ in range(substeps):
        k1 = f(h)
        k2 = f(h + 0.5 * step * k1)
        k3 = f(h + 0.5 * step * k2)
        k4 = f(h + step * k3)
        h = h + step / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return h


def respond(t, V, experiment, P, rtol=1e-10):
    """The clean response at the sample times: x1 (stepping) or x_p (fixed body)."""
    fixed = experiment == "fixed_body"
    rhs = rhs_fixed if fixed else rhs_stepping
    scale = (
        np.array([1e-6, 1e-3, 1e-6]) if fixed else np.array([1e-6, 1e-3, 1e-6, 1e-3, 1e-6, 1e-6])
    )
    ih = 2 if fixed else 4
    y = np.zeros(scale.size)
    x = np.zeros(t.size)
    Vprev = 0.0
    for k in range(t.size - 1):
        y[ih] = _bouc_wen_jump(y[ih], Vprev, V[k], P)
        Vk = Vprev = V[k]
        sol = solve_ivp(
            lambda _t, u: rhs(u * scale, Vk, 0.0, P) / scale,
            (t[k], t[k + 1]),
            y / scale,
            method="DOP853",
            rtol=rtol,
            atol=1e-7,
        )
        if not sol.success:
            raise RuntimeError(sol.message)
        y = sol.y[:, -1] * scale
        x[k + 1] = y[0]
    return x


# --- the sensor -------------------------------------------------------------------------


def pink(n, rng):
    """Unit-variance 1/f noise (spectrum shaped in the frequency domain)."""
    f = np.fft.rfftfreq(n)
    spec = rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)
    spec[1:] /= np.sqrt(f[1:])
    spec[0] = 0.0
    x = np.fft.irfft(spec, n)
    return x / x.std()


def sense(x, rng, white, coloured):
    noisy = x + white * rng.standard_normal(x.size) + coloured * pink(x.size, rng)
    return np.clip(np.round(noisy / QUANTUM) * QUANTUM, -SENSOR_RANGE, SENSOR_RANGE)


# --- a device and a case ----------------------------------------------------------------

#: the searched ranges that a device is drawn from (the identification must cover them)
RANGES = {
    "alpha": (0.02, 0.9),
    "beta": (1e-4, 5e-3),  # magnitude [1/V]; drawn with either sign (beta + gamma > 0)
    "gamma": (1e-4, 5e-3),
    "mu_s": (0.3, 0.8),
    "sigma0": (5e5, 3e6),
}


def draw_device(rng, nuisance=0.2):
    """Device constants: hysteresis and friction drawn across RANGES, the nuisance
    constants up to +-`nuisance` off the assumed values, d33 within +-5 %."""
    lo, hi = RANGES["alpha"]
    d = {"alpha": float(rng.uniform(lo, hi))}
    while True:
        b = float(np.exp(rng.uniform(*np.log(RANGES["beta"]))) * rng.choice([-1, 1]))
        g = float(np.exp(rng.uniform(*np.log(RANGES["gamma"]))) * rng.choice([-1, 1]))
        if b + g > 0:  # h saturates: the loop stays bounded
            break
    d["beta"], d["gamma"] = b, g
    d["mu_s"] = float(rng.uniform(*RANGES["mu_s"]))
    d["mu_k"] = float(d["mu_s"] * rng.uniform(0.7, 0.9))
    d["sigma0"] = float(np.exp(rng.uniform(*np.log(RANGES["sigma0"]))))
    d["d33"] = DEFAULTS["d33"] * float(rng.uniform(0.95, 1.05))
    for name in ("sigma1", "v_s", "c_p"):
        d[name] = DEFAULTS[name] * float(1.0 + rng.uniform(-nuisance, nuisance))
    return d


#: (file, shape, direction, V_max, cycles, experiment)
PLAN_FULL = [
    ("fwd_ellipse_100V.csv", "ellipse", "forward", 100.0, 15, "stepping"),
    ("bwd_ellipse_100V.csv", "ellipse", "backward", 100.0, 15, "stepping"),
    ("fwd_triangle_100V.csv", "triangle", "forward", 100.0, 15, "stepping"),
    ("fixed_ellipse_100V.csv", "ellipse", "forward", 100.0, 5, "fixed_body"),
    ("fixed_triangle_60V.csv", "triangle", "forward", 60.0, 5, "fixed_body"),
]
PLAN_SMALL = [
    ("fwd_ellipse_100V.csv", "ellipse", "forward", 100.0, 3, "stepping"),
    ("bwd_triangle_100V.csv", "triangle", "backward", 100.0, 3, "stepping"),
    ("fixed_ellipse_100V.csv", "ellipse", "forward", 100.0, 2, "fixed_body"),
]


def make(
    folder,
    seed,
    *,
    plan=PLAN_FULL,
    fs=100e3,
    white=3e-9,
    coloured=1.5e-9,
    device=None,
    drive_object=True,
    noise_seeds=None,
):
    """Simulate a device and write its case. Returns the truth (not written to folder).

    `noise_seeds` (optional) lists extra noise draws: for each, the same clean
    responses are written again with other sensor noise into ``folder/noise_<k>``.
    """
    rng = np.random.default_rng(seed)
    dev = draw_device(rng) if device is None else dict(device)
    P = {**DEFAULTS, **dev}
    clean = []
    for name, shape, direction, V_max, cycles, experiment in plan:
        t, V = command(shape, direction, V_max, cycles, fs)
        clean.append(
            (
                name,
                t,
                V,
                respond(t, V, experiment, P),
                experiment,
                {
                    "shape": shape,
                    "direction": direction,
                    "V_max": V_max,
                    "T": 3e-3,
                    "t_r": 5e-4,
                    "cycles": cycles,
                },
            )
        )
    folders = [(Path(folder), seed)] + [
        (Path(folder) / f"noise_{k}", s) for k, s in enumerate(noise_seeds or ())
    ]
    for out, nseed in folders:
        nrng = np.random.default_rng(10_000 + nseed)
        recs = [(n, t, V, sense(x, nrng, white, coloured), e, d) for n, t, V, x, e, d in clean]
        write_case(out, recs, drive_object=drive_object)
    floor = math.sqrt(white**2 + coloured**2 + QUANTUM**2 / 12)
    return {"device": dev, "noise": floor, "seed": seed}


def write_case(folder, recs, *, drive_object=True, known=None):
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    entries = []
    for name, t, V, x, experiment, drive in recs:
        with open(folder / name, "w") as f:
            f.write("# independent test recording\nt,V,x\n")
            for row in zip(t, V, x):
                f.write(f"{row[0]:.9e},{row[1]:.6f},{row[2]:.6e}\n")
        e = {"file": name, "experiment": experiment}
        if drive_object:
            e["drive"] = drive
        entries.append(e)
    meta = {
        "description": "independent IDM case",
        "parameters": known if known is not None else {"m1": 0.17575, "m2": 0.015},
        "recordings": entries,
    }
    (folder / "case.json").write_text(json.dumps(meta, indent=2) + "\n")
    return folder
