r"""The diagnosis exam: IDM cases with a concealed effect, made without idm_jax.

Each effect of the vocabulary is written again here from its physical description, in a
parameterisation of its own (not :mod:`idm_jax.effects`'), and integrated with the
device of :mod:`independent` (scipy's DOP853 between the samples of the DA converter's
held 12-bit command, nuisance constants drawn off their assumed values, white + 1/f
sensor noise, 10 nm quantum) plus a slow drift of the sensor's offset:

============================  ===========================================================
truth                         written here as
============================  ===========================================================
external_force                an inclined track: ``F = -m1 g sin(theta)``
preload_spring                a spring of natural frequency ``f_s`` with the main body
friction_position_dependence  periodic roughness: ``mu (1 + a sin(2 pi x1 / lam + phi))``
normal_force_modulation       the clamp follows the PE's length: ``N + k_n (x2 - x1)``
mount_compliance              the track on a spring: mass, natural frequency, damping ratio
amplifier_bandwidth           a second-order amplifier (``f_a``, ``zeta``), or RC (``f_a``)
piezo_creep                   a Prony series of two lags of the PE's stroke
rate_dependent_hysteresis     ``alpha (1 + k tanh(|dV/dt| / r0))``, dV/dt per sample
sensor_lowpass                a two-pole (critically damped) sensor of cut-off ``f_c``
sensor_gain                   a gain error and a cubic nonlinearity ``e x + c (x/10um)^3``
============================  ===========================================================

An effect's strength is set by its visibility: the RMS of what it changes in the clean
recordings, as a multiple of the noise floor (:func:`make`'s ``visibility``).
"""

from __future__ import annotations

import math

import numpy as np
from independent import PLAN_SMALL, command, draw_device, pink, quantise, write_case
from reference import DEFAULTS
from scipy.integrate import solve_ivp

G = 9.81
QUANTUM = 10e-9
#: effect -> (its parameters at unit strength, how strength scales them)
UNIT = {
    "external_force": {"theta": 0.02},  # rad
    "preload_spring": {"f_s": 30.0},  # Hz (k = m1 (2 pi f_s)^2; strength ~ f_s^2)
    "friction_position_dependence": {"a": 0.1, "lam": 4e-6, "phi": 0.7},
    "normal_force_modulation": {"k_n": 2e5},  # N/m
    "mount_compliance": {"m_t": 0.05, "f_t": 400.0, "zeta_t": 0.05},
    "amplifier_bandwidth": {"f_a": 20e3, "zeta": 0.7},
    "piezo_creep": {"k1": 0.02, "tau1": 1e-3, "k2": 0.02, "tau2": 1e-2},
    "rate_dependent_hysteresis": {"k": 0.3, "r0": 3e5},
    "sensor_lowpass": {"f_c": 20e3},
    "sensor_gain": {"e": 0.01, "c": 2e-9},
}
#: the parameter that the strength scales (others stay), and how: "lin" multiplies it,
#: "inv" divides it (a bandwidth: weaker when larger), "sq" scales its square
STRENGTH = {
    "external_force": ("theta", "lin"),
    "preload_spring": ("f_s", "sq"),
    "friction_position_dependence": ("a", "lin"),
    "normal_force_modulation": ("k_n", "lin"),
    "mount_compliance": ("f_t", "inv"),
    "amplifier_bandwidth": ("f_a", "inv"),
    "piezo_creep": (("k1", "k2"), "lin"),
    "rate_dependent_hysteresis": ("k", "lin"),
    "sensor_lowpass": ("f_c", "inv"),
    "sensor_gain": (("e", "c"), "lin"),
}
EFFECTS = tuple(UNIT)


def scaled(effect, s, base=None):
    """The effect's parameters at strength `s` (1 = :data:`UNIT`)."""
    p = dict(UNIT[effect] if base is None else base)
    names, how = STRENGTH[effect]
    for n in (names,) if isinstance(names, str) else names:
        p[n] = p[n] * (s if how == "lin" else 1 / s if how == "inv" else math.sqrt(s))
    return p


# --- the device with its effects ---------------------------------------------------------


#: the states an effect adds, with their scales
STATES = {
    "mount_compliance": (1e-6, 1e-3),  # track position [m], velocity [m/s]
    "amplifier_bandwidth": (100.0, 1e6),  # the PE's voltage [V] and its rate [V/s]
    "piezo_creep": (1e-6, 1e-6),  # the two lags [m]
    "sensor_lowpass": (1e-6, 1e-3),  # the sensor's output [m] and its rate
}


def _layout(effects, fixed):
    """Index of each effect's first state, and the scales of the whole state."""
    scale = [1e-6, 1e-3, 1e-6] if fixed else [1e-6, 1e-3, 1e-6, 1e-3, 1e-6, 1e-6]
    index = {}
    for name in effects:
        index[name] = len(scale)
        scale += list(STATES.get(name, ()))
    return index, np.array(scale)


def _rhs(y, Vc, rate, P, effects, fixed):
    """Right-hand side; y = [x1, v1, x2, v2, h, z] (stepping) or [xp, vp, h] (rig),
    then the effects' states in the order of `effects`."""
    at, _ = _layout(effects, fixed)
    dy = np.zeros_like(y)
    # the voltage on the PE
    V, dV = Vc, 0.0
    if "amplifier_bandwidth" in effects:
        j = at["amplifier_bandwidth"]
        a = effects["amplifier_bandwidth"]
        w = 2 * math.pi * a["f_a"]
        V, u = y[j], y[j + 1]
        if a.get("zeta") is None:  # RC: tau dV/dt = Vc - V
            dy[j] = w * (Vc - V)
            dy[j + 1] = 0.0
            dV = dy[j]
        else:
            dy[j] = u
            dy[j + 1] = w * w * (Vc - V) - 2 * a["zeta"] * w * u
            dV = u
    ih = 2 if fixed else 4
    h = y[ih]
    alpha = P["alpha"]
    if "rate_dependent_hysteresis" in effects:
        r = effects["rate_dependent_hysteresis"]
        alpha = alpha * (1 + r["k"] * math.tanh(abs(rate) / r["r0"]))
    dy[ih] = alpha * P["d33"] * dV - P["beta"] * abs(dV) * h - P["gamma"] * dV * abs(h)
    stroke = P["d33"] * V - h
    if "piezo_creep" in effects:
        j = at["piezo_creep"]
        c = effects["piezo_creep"]
        for m, (kk, tau) in enumerate(((c["k1"], c["tau1"]), (c["k2"], c["tau2"]))):
            dy[j + m] = (kk * (P["d33"] * V - h) - y[j + m]) / tau
            stroke = stroke + y[j + m]
    Fp = P["k_p"] * stroke  # the PE's blocked force
    if fixed:
        xp, vp = y[0], y[1]
        dy[0] = vp
        dy[1] = (Fp - P["c_p"] * vp - P["k_p"] * xp) / P["m_p"]
    else:
        x1, v1, x2, v2, z = y[0], y[1], y[2], y[3], y[5]
        xt = vt = 0.0
        if "mount_compliance" in effects:
            j = at["mount_compliance"]
            xt, vt = y[j], y[j + 1]
        N = P["N"]
        if "normal_force_modulation" in effects:
            N = N + effects["normal_force_modulation"]["k_n"] * (x2 - x1)
        N = max(N, 0.05 * P["N"])
        scale = 1.0
        if "friction_position_dependence" in effects:
            f = effects["friction_position_dependence"]
            scale = 1 + f["a"] * math.sin(2 * math.pi * x1 / f["lam"] + f["phi"])
        Fs, Fc = P["mu_s"] * N * scale, P["mu_k"] * N * scale
        vr = v1 - vt
        g = Fc + (Fs - Fc) * math.exp(-((vr / P["v_s"]) ** 2))
        Fh = P["sigma0"] * z
        zdot = vr - abs(vr) * math.copysign(1.0, Fh) * abs(Fh / g) ** P["n"]
        Ff = Fh + P["sigma1"] * zdot + P["sigma2"] * vr
        inner = -P["c_p"] * (v1 - v2) - P["k_p"] * (x1 - x2) + Fp
        F_ext = 0.0
        if "external_force" in effects:
            F_ext -= P["m1"] * G * math.sin(effects["external_force"]["theta"])
        if "preload_spring" in effects:
            F_ext -= P["m1"] * (2 * math.pi * effects["preload_spring"]["f_s"]) ** 2 * x1
        dy[0], dy[1] = v1, (inner - Ff + F_ext) / P["m1"]
        dy[2], dy[3] = v2, -inner / P["m2"]
        dy[5] = zdot
        if "mount_compliance" in effects:
            j = at["mount_compliance"]
            m = effects["mount_compliance"]
            w = 2 * math.pi * m["f_t"]
            dy[j] = vt
            dy[j + 1] = Ff / m["m_t"] - w * w * xt - 2 * m["zeta_t"] * w * vt
    if "sensor_lowpass" in effects:
        j = at["sensor_lowpass"]
        w = 2 * math.pi * effects["sensor_lowpass"]["f_c"]
        dy[j] = y[j + 1]
        dy[j + 1] = w * w * (y[0] - y[j]) - 2 * w * y[j + 1]
    return dy


def _jump(h, V0, V1, alpha, P, substeps=8):
    """h after the held command jumps from V0 to V1 (rate independent, RK4 in V)."""
    dV = V1 - V0
    if dV == 0.0:
        return h
    sg = math.copysign(1.0, dV)
    step = dV / substeps
    for _ in range(substeps):

        def f(hh):
            return alpha * P["d33"] - P["beta"] * sg * hh - P["gamma"] * abs(hh)

        k1 = f(h)
        k2 = f(h + 0.5 * step * k1)
        k3 = f(h + 0.5 * step * k2)
        k4 = f(h + step * k3)
        h = h + step / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return h


def respond(t, V, experiment, P, effects, rtol=1e-9):
    """The clean sensor reading at the sample times, with `effects` (name -> params)."""
    fixed = experiment == "fixed_body"
    effects = {
        k: v
        for k, v in effects.items()
        if not fixed
        or k
        in (
            "amplifier_bandwidth",
            "piezo_creep",
            "rate_dependent_hysteresis",
            "sensor_lowpass",
            "sensor_gain",
        )
    }
    at, scale = _layout(effects, fixed)
    y = np.zeros(scale.size)
    ih = 2 if fixed else 4
    x = np.zeros(t.size)
    Vprev = 0.0
    smooth = "amplifier_bandwidth" in effects  # h then follows the amplifier's output
    for k in range(t.size - 1):
        dt = t[k + 1] - t[k]
        rate = (V[k] - Vprev) / dt
        if not smooth:
            alpha = P["alpha"]
            if "rate_dependent_hysteresis" in effects:
                r = effects["rate_dependent_hysteresis"]
                alpha = alpha * (1 + r["k"] * math.tanh(abs(rate) / r["r0"]))
            y[ih] = _jump(y[ih], Vprev, V[k], alpha, P)
        Vk, Vprev = V[k], V[k]
        sol = solve_ivp(
            lambda _t, u, Vk=Vk, rate=rate: _rhs(u * scale, Vk, rate, P, effects, fixed) / scale,
            (t[k], t[k + 1]),
            y / scale,
            method="DOP853",
            rtol=rtol,
            atol=1e-7,
        )
        if not sol.success:
            raise RuntimeError(sol.message)
        y = sol.y[:, -1] * scale
        x[k + 1] = y[at.get("sensor_lowpass", 0)]
    if "sensor_gain" in effects:
        s = effects["sensor_gain"]
        x = x * (1 + s["e"]) + s["c"] * (x / 10e-6) ** 3
    return x


# --- a case ------------------------------------------------------------------------------


#: the exam's small plan (file, shape, direction, V_max, cycles, experiment): forward and
#: backward runs of the same drive, as a lab records them to see an asymmetry (a force
#: along the track, an asymmetric loop: with two different drives the friction law's
#: six parameters can tune each direction apart), and the fixed-body rig
PLAN_EXAM = [
    PLAN_SMALL[0],
    ("bwd_ellipse_100V.csv", "ellipse", "backward", 100.0, 3, "stepping"),
    PLAN_SMALL[2],
]


def make(
    folder,
    effect,
    seed,
    *,
    visibility=10.0,
    plan=PLAN_EXAM,
    fs=50e3,
    white=3e-9,
    coloured=1.5e-9,
    drift=5e-9,
):
    """Write a case with `effect` (a name of :data:`EFFECTS`, a tuple of them, or None
    for a control) concealed at `visibility` times the noise floor (RMS over the case of
    what the effect changes). Returns the truth (not written to the folder)."""
    rng = np.random.default_rng(seed)
    dev = draw_device(rng)
    P = {**DEFAULTS, **dev}
    names = () if effect is None else (effect,) if isinstance(effect, str) else tuple(effect)
    drives = []
    for name, shape, direction, V_max, cycles, experiment in plan:
        t, V = command(shape, direction, V_max, cycles, fs)
        d = {"shape": shape, "direction": direction, "V_max": V_max, "T": 3e-3}
        drives.append((name, t, V, experiment, {**d, "t_r": 5e-4, "cycles": cycles}))
    clean0 = [respond(t, V, e, P, {}) for _, t, V, e, _ in drives]
    floor = math.sqrt(white**2 + coloured**2 + QUANTUM**2 / 12)
    effects, strengths, shown = {}, {}, {}
    for name in names:
        variant = dict(UNIT[name])
        if name == "amplifier_bandwidth" and rng.random() < 0.5:
            variant["zeta"] = None  # first order (RC) for some devices
        if name == "sensor_gain" and rng.random() < 0.5:
            variant["c"] = 0.0  # a pure gain error for some devices
        s, best, lo, hi = 1.0, (math.inf, 1.0, 0.0), 0.0, math.inf
        for _ in range(12):  # set the strength so that the effect shows at `visibility`
            trial = {**effects, name: scaled(name, s, variant)}
            alone = [respond(t, V, e, P, {name: trial[name]}) for _, t, V, e, _ in drives]
            d = np.concatenate([a - c for a, c in zip(alone, clean0)])
            vis = float(np.sqrt(np.mean(d**2))) / floor
            best = min(best, (abs(math.log(max(vis, 1e-300) / visibility)), s, vis))
            if vis <= 0 or abs(vis / visibility - 1) < 0.15:
                break
            # every kind of scaling makes the effect grow with s (a bandwidth divided by
            # it, a square scaled by it): a step of the ratio, at most a decade, until
            # the target is bracketed, then bisection in log s (a resonance can make
            # the visibility steep in s)
            if vis < visibility:
                lo = max(lo, s)
            else:
                hi = min(hi, s)
            step = s * float(np.clip(visibility / vis, 0.1, 10.0))
            s = math.sqrt(lo * hi) if lo > 0 and hi < math.inf else step
        _, s, shown[name] = best  # the strength measured closest to `visibility`
        effects[name], strengths[name] = scaled(name, s, variant), s
    clean = [respond(t, V, e, P, effects) for _, t, V, e, _ in drives] if names else clean0
    nrng = np.random.default_rng(20_000 + seed)
    recs = []
    for (name, t, V, e, d), x in zip(drives, clean):
        off = drift * (t / t[-1]) + drift * 0.3 * math.sin(rng.uniform(0, 6.28))
        noisy = x + off + white * nrng.standard_normal(x.size) + coloured * pink(x.size, nrng)
        recs.append((name, t, V, np.clip(np.round(noisy / QUANTUM) * QUANTUM, -25e-6, 25e-6), e, d))
    write_case(folder, recs)
    return {
        "effects": {n: effects[n] for n in names},
        "strength": strengths,
        "visibility": visibility,
        "shown": shown,  # the visibility each effect was set to (alone, at the truth)
        "noise": floor,
        "device": dev,
        "seed": seed,
    }


__all__ = ["EFFECTS", "PLAN_EXAM", "make", "quantise", "respond"]
