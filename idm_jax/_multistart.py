"""The multi-start search of :func:`idm_jax.identify`: the box the starts cover, their
Latin-hypercube draws, the screen that simulates every start once, and the warm-ups that
compile a stage's programs ahead of it (:mod:`idm_jax._ahead`)."""

from __future__ import annotations

import dataclasses
import math
from functools import partial

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._ahead import Pending
from ._simulate import TSIT5_SOLVER
from .fit import fit_batch
from .fit._problem import build_problem
from .io import Recording

#: The box the starts cover: name -> (kind, low, high). "signed_log": magnitude
#: log-uniform in [low, high], either sign; "log": log-uniform; "linear": uniform;
#: "ratio": mu_k as a fraction of mu_s.
SEARCH_BOX = {
    "alpha": ("linear", 0.0, 3.0),
    "beta": ("signed_log", 1e-5, 1e-2),
    "gamma": ("signed_log", 1e-5, 1e-2),
    "mu_s": ("linear", 0.1, 1.0),
    "mu_k": ("ratio", 0.4, 1.0),
    "sigma0": ("log", 1e5, 1e7),
    "sigma1": ("log", 30.0, 3000.0),
    "sigma2": ("log", 0.1, 10.0),
    "v_s": ("log", 1e-4, 1e-2),
}

#: The drive span [V] that :data:`SEARCH_BOX`'s beta and gamma are set for (the paper's)
V_REFERENCE = 100.0

#: The ODE solves of an identification: Tsit5 at rtol = atol = 1e-7 on the scaled state
#: (within 0.1 nm of an independent scipy integration over 15 held-drive cycles at
#: 100 kHz, tests/test_identify_independent.py; 1.4x fewer steps than 1e-8).
IDENTIFY_CONFIG = dataclasses.replace(
    TSIT5_SOLVER, rtol=1e-7, atol=1e-7, adjoint=diffrax.ForwardMode()
)


def voltage_scale(recordings) -> dict[str, float]:
    r"""Factors on :data:`SEARCH_BOX`'s Bouc-Wen `beta` and `gamma` [1/V] for drives far
    from the paper's 100 V: $\beta V$ and $\gamma V$ are what shape the loop, so a rig
    driven over a span of 3.6 V (an amplifier's input) needs a box 28 times higher.
    Spans of 33-300 V keep the box."""
    span = max((float(np.ptp(r.V)) for r in recordings), default=0.0)
    f = V_REFERENCE / span if span > 0 else 1.0
    return {} if 1.0 / 3.0 <= f <= 3.0 else {"beta": f, "gamma": f}


def draw(names, n, rng, base: dict, scale: dict | None = None) -> list[dict]:
    """`n` Latin-hypercube points of `names` over :data:`SEARCH_BOX` (others: `base`),
    each box's bounds times `scale`'s factor for that name (:func:`voltage_scale`)."""
    scale = scale or {}
    boxed = [nm for nm in names if nm in SEARCH_BOX]
    u = np.empty((n, len(boxed)))
    for j in range(len(boxed)):
        u[:, j] = (rng.permutation(n) + rng.uniform(size=n)) / n
    out = []
    for i in range(n):
        d = dict(base)
        for j, nm in enumerate(boxed):
            kind, lo, hi = SEARCH_BOX[nm]
            lo, hi = lo * scale.get(nm, 1.0), hi * scale.get(nm, 1.0)
            if kind == "linear":
                d[nm] = lo + (hi - lo) * u[i, j]
            elif kind == "log":
                d[nm] = math.exp(math.log(lo) + (math.log(hi) - math.log(lo)) * u[i, j])
            elif kind == "signed_log":
                v = 2.0 * u[i, j] - 1.0  # sign and magnitude from one coordinate
                mag = math.exp(math.log(lo) + (math.log(hi) - math.log(lo)) * abs(v))
                d[nm] = math.copysign(mag, v)
            elif kind == "ratio":
                d[nm] = lo + (hi - lo) * u[i, j]  # resolved below (needs mu_s)
        if "mu_k" in boxed:
            d["mu_k"] = d["mu_k"] * d.get("mu_s", base.get("mu_s", 0.55))
        out.append(d)
    return out


@eqx.filter_jit
def screen_costs(Y, problem):
    """Per start: the residual sum of squares, the one with the best scaling of the
    prediction (exact for d33 on the fixed body: the rig is linear in it), the scale."""

    def one(y):
        ssr = a = b = c = jnp.zeros(())
        bad = jnp.zeros((), bool)
        for p, x, w in zip(problem.predict(y), problem.data, problem.sample_weights):
            ok = jnp.isfinite(p)
            bad = bad | ~jnp.all(ok)
            p = jnp.where(ok, p, 0.0)
            ssr += jnp.sum(w * (p - x) ** 2)
            a += jnp.sum(w * p * x)
            b += jnp.sum(w * p * p)
            c += jnp.sum(w * x * x)
        b = jnp.maximum(b, 1e-300)
        scaled = jnp.where(a > 0, c - a * a / b, c)  # d33 > 0: at best 0 if a <= 0
        return (jnp.where(bad, jnp.inf, ssr), jnp.where(bad, jnp.inf, scaled), a / b)

    return jax.lax.map(one, Y)


def start_vectors(problem_specs, starts: list[dict]):
    return jnp.asarray([[s.to_y(float(d[s.name])) for s in problem_specs] for d in starts])


def with_extra(starts: list[dict], extra, names) -> list[dict]:
    """`starts` plus the user's points (their values of `names` over the first start)."""
    out = list(starts)
    for e in extra:
        if any(n in e for n in names):
            out.append({**starts[0], **{n: float(e[n]) for n in names if n in e}})
    return out


def screen(params, recs, free, starts, *, drive, scale_d33):
    """Simulate every start once: (starts sorted best first, their costs [m^2])."""
    problem, _, recs, specs = build_problem(params, recs, free, IDENTIFY_CONFIG, drive=drive)
    ssr, ssr_scaled, scale = (
        np.asarray(a) for a in screen_costs(start_vectors(specs, starts), problem)
    )
    key = ssr_scaled if scale_d33 else ssr
    key = np.where(np.isfinite(key), key, np.inf)
    order = np.argsort(key)
    out = []
    for i in order:
        d = dict(starts[i])
        if scale_d33 and np.isfinite(scale[i]) and scale[i] > 0:
            d["d33"] = d["d33"] * float(scale[i])
        out.append({k: v for k, v in d.items() if k in free})
    return out, key[order]


def shorten(rec: Recording, cycles: int) -> Recording:
    """The first `cycles` periods of a recording (for the screens)."""
    n = int(np.searchsorted(rec.t - rec.t[0], cycles * rec.period() * (1 + 1e-9), side="right"))
    if n >= len(rec) - 1:
        return rec
    drv = dict(rec.drive, cycles=cycles) if rec.drive else None
    return dataclasses.replace(rec, t=rec.t[:n], V=rec.V[:n], x=rec.x[:n], drive=drv)


def _source(drive) -> str | None:
    return drive.get() if isinstance(drive, Pending) else drive


def warm_screen(params, recs, free, starts, drive) -> None:
    """Compile the screen of `starts` under `drive` (a source, or a :class:`Pending` one)."""
    src = _source(drive)
    if src is not None:
        problem, _, _, specs = build_problem(params, recs, free, IDENTIFY_CONFIG, drive=src)
        screen_costs.lower(start_vectors(specs, starts), problem).compile()


def warm_refine(params, recs, free, starts, drive, solver, *, lanes: int, stretch=None) -> None:
    """Compile the batched refinement of `lanes` starts under `drive` with `solver`."""
    src = _source(drive)
    if src is not None:
        fit_batch(
            params,
            [recs] * lanes,
            list(free),
            starts=None
            if starts is None
            else [{k: v for k, v in d.items() if k in free} for d in starts[:lanes]],
            drive=src,
            config=IDENTIFY_CONFIG,
            solver=solver,
            stretch=stretch,
            compile_only=True,
        )


def warm_jobs(params, first, later, joint, sources, pending, refine, solver, joint_solver):
    """The warm-ups of an identification, in the order its stages need them.

    `first`, `later`: ``(name, recordings, whole, free, starts)`` of the first screened
    stage and of the stepping stage after it (or None), `whole` the full recordings its
    best start is continued on (or None); `joint`: ``(recordings, free)``;
    `sources` the first stage's drive sources; `pending` the source its screen ranks
    first (the later stages' source). Every program but the first screen compiles on
    the spare core: the first stage's other screens and its refinement under the first
    source, then the later stages' programs under the pending source.
    """
    name, recs, full, free, starts = first
    jobs = [
        (f"{name}:screen:{src}", partial(warm_screen, params, recs, free, starts, src))
        for src in sources[1:]
    ]
    lanes = min(refine, len(starts))
    jobs.append(
        (
            f"{name}:refine:{sources[0]}",
            partial(warm_refine, params, recs, free, starts, sources[0], solver, lanes=lanes),
        )
    )
    if later is not None:
        name, recs, full, free, starts = later
        lanes = min(refine, len(starts))
        jobs.append((f"{name}:screen:*", partial(warm_screen, params, recs, free, starts, pending)))
        jobs.append(
            (
                f"{name}:refine:*",
                partial(warm_refine, params, recs, free, starts, pending, solver, lanes=lanes),
            )
        )
        if full is not None:
            jobs.append(
                (
                    f"{name}:whole:*",
                    partial(warm_refine, params, full, free, starts, pending, solver, lanes=1),
                )
            )
    recs, free = joint
    ones = np.ones(len(free))
    jobs.append(
        (
            "joint",
            partial(
                warm_refine, params, recs, free, None, pending, joint_solver, lanes=1, stretch=ones
            ),
        )
    )
    return jobs
