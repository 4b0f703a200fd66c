r"""Design families: the feasible waveforms of :mod:`idm_jax.design`.

:class:`Constraints` holds what the user allows (amplitude, minimum, slew rate, period);
a family (:class:`SuperellipseFamily`, :class:`FreeformFamily`) maps unconstrained
parameters ``theta`` (a dict of arrays, what optax updates) to a waveform that keeps
them by construction (bounded quantities through a sigmoid), so every iterate of the
design is feasible.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._errors import DesignError
from ._freeform import Fourier, fourier_fit
from .waveforms import V_AMPLIFIER, AbstractWaveform, Superellipse


def _sign(direction: str) -> float:
    if direction not in ("forward", "backward"):
        raise DesignError(f"direction must be 'forward' or 'backward', got {direction!r}")
    return 1.0 if direction == "forward" else -1.0


def _tau_span(waveform, cycles: int):
    # Phase time at the end of `cycles` periods: equal to physical time for most
    # waveforms; counted in cycles for the superellipse (corners fixed in phase time).
    return waveform.tau_span(cycles)


@dataclass(frozen=True)
class Constraints:
    """What the user allows: |V| <= v_limit, V >= v_min, |dV/dt| <= slew_limit, period.

    `period` [s] fixes the period; ``None`` frees it inside `period_bounds` [s].
    """

    v_limit: float = V_AMPLIFIER
    v_min: float = 0.0
    slew_limit: float | None = None
    period: float | None = 3e-3
    period_bounds: tuple[float, float] = (5e-4, 2e-2)

    def __post_init__(self):
        if not (0 < self.v_limit <= V_AMPLIFIER):
            raise DesignError(
                f"amplitude limit {self.v_limit} V must be in (0, {V_AMPLIFIER:g}] V "
                "(the amplifier's range)"
            )
        if not (-self.v_limit <= self.v_min < self.v_limit):
            raise DesignError(
                f"v_min = {self.v_min} V must satisfy -v_limit <= v_min < v_limit = "
                f"{self.v_limit} V"
            )
        if self.slew_limit is not None and not self.slew_limit > 0:
            raise DesignError(f"slew limit {self.slew_limit} V/s must be positive")
        lo, hi = self.period_bounds
        if not 0 < lo < hi:
            raise DesignError(f"period bounds {self.period_bounds} must satisfy 0 < lo < hi")
        if self.period is not None and not self.period > 0:
            raise DesignError(f"period {self.period} s must be positive")

    @property
    def T_max(self) -> float:
        return float(self.period if self.period is not None else self.period_bounds[1])

    def check(self, waveform: AbstractWaveform, n: int = 20001, rtol: float = 1e-9) -> dict:
        """Measure the waveform on a fine grid of one period; return the violations.

        The grid is uniform in phase time (dense where a superellipse is steep); the
        slope is dV/dt = (dV/dtau)/(dt/dtau). Returns a dict with ``V_max``, ``V_min``,
        ``slew_max`` (inf for an infinite slope) and ``ok``.
        """
        T = float(waveform.period)
        tau = np.linspace(0.0, float(_tau_span(waveform, 1)), n, endpoint=False)
        d = jax.vmap(waveform.drive)(jnp.asarray(tau))
        V = np.asarray(d.V)
        dt = np.asarray(d.dt)
        dV = np.asarray(d.dV)
        with np.errstate(divide="ignore", invalid="ignore"):
            slope = np.where(dt > 0, np.abs(dV) / dt, np.where(dV != 0, np.inf, 0.0))
        slew = float(np.max(slope))
        if isinstance(waveform, Superellipse) and float(waveform.p) != 1.0:
            slew = math.inf  # the fall's end (p > 1) or start (p < 1) is vertical
        tol = rtol * self.v_limit
        ok = (V.max() <= self.v_limit + tol) and (V.min() >= max(self.v_min, -self.v_limit) - tol)
        if self.slew_limit is not None:
            ok = ok and slew <= self.slew_limit * (1 + 1e-6)
        if self.period is not None:
            ok = ok and abs(T - self.period) <= 1e-12 * self.period
        else:
            lo, hi = self.period_bounds
            ok = ok and lo * (1 - 1e-12) <= T <= hi * (1 + 1e-12)
        return {
            "V_max": float(V.max()),
            "V_min": float(V.min()),
            "slew_max": slew,
            "T": T,
            "ok": bool(ok),
        }


def _f64(tree):
    # Strongly typed float64 leaves: optax's updates keep them so, and the compiled
    # objective is reused at every iteration (weak types would recompile once).
    return jax.tree.map(lambda x: jnp.asarray(x, dtype=jnp.float64), tree)


def _logit(x):
    x = float(np.clip(x, 1e-6, 1 - 1e-6))
    return math.log(x / (1 - x))


def _bounded(u, lo, hi):
    return lo + (hi - lo) * jax.nn.sigmoid(u)


def _unbounded(x, lo, hi):
    return _logit((x - lo) / (hi - lo))


class AbstractFamily(eqx.Module):
    """A map from unconstrained parameters ``theta`` to a feasible waveform."""

    constraints: Constraints = eqx.field(static=True)
    direction: str = eqx.field(static=True)

    def period(self, theta):
        c = self.constraints
        if c.period is not None:
            return jnp.asarray(c.period, dtype=float)
        lo, hi = c.period_bounds
        return jnp.exp(_bounded(theta["logT"], math.log(lo), math.log(hi)))

    def _period_theta(self, T):
        c = self.constraints
        if c.period is not None:
            return {}
        lo, hi = c.period_bounds
        if not lo <= T <= hi:
            raise DesignError(f"start period {T} s is outside the period bounds {c.period_bounds}")
        return {"logT": jnp.asarray(_unbounded(math.log(T), math.log(lo), math.log(hi)))}

    def waveform(self, theta) -> AbstractWaveform:
        raise NotImplementedError

    def describe(self, theta) -> dict:
        raise NotImplementedError

    def summary(self, theta) -> dict:
        """A few scalars describing the waveform (for the optimisation history)."""
        return {"T": float(self.period(theta))}


class SuperellipseFamily(AbstractFamily):
    r"""Superellipse drives: exponent `p`, rise fraction $t_r/T$, `V_max`, period `T`.

    `p` in `p_bounds` and $t_r/T$ in `rise_bounds` through sigmoids (p in log space),
    $V_{max} \in (0, V_{lim}]$. Names in `fixed` keep their start value. Requires
    $V_{min} \le 0$ (the family spans $[0, V_{max}]$). Under a slew limit `p` is fixed
    to 1 (see the module docstring).
    """

    p_bounds: tuple[float, float] = eqx.field(static=True, default=(0.25, 8.0))
    rise_bounds: tuple[float, float] = eqx.field(static=True, default=(0.02, 0.98))
    fixed: tuple[str, ...] = eqx.field(static=True, default=())
    start: tuple[float, float, float, float] = eqx.field(
        static=True, default=(2.0, 1 / 6, 100.0, 3e-3)
    )
    # The superellipse's own orientation: the design direction's (False), or the
    # opposite one (True): a "backward" superellipse with p < 1 steps *forward*, and
    # further than any forward-oriented member (see the map, docs/design.md).
    mirrored: bool = eqx.field(static=True, default=False)

    def __check_init__(self):
        if self.constraints.v_min > 0:
            raise DesignError(
                f"the superellipse family spans 0..V_max, below v_min = "
                f"{self.constraints.v_min} V: use --family freeform, or v_min <= 0"
            )
        bad = set(self.fixed) - {"p", "rise", "V_max"}
        if bad:
            raise DesignError(f"unknown fixed name(s) {sorted(bad)}; choose from p, rise, V_max")

    @property
    def slew_limited(self) -> bool:
        return self.constraints.slew_limit is not None

    def init(
        self,
        p: float | None = None,
        rise: float | None = None,
        V_max: float | None = None,
        T: float | None = None,
    ) -> dict:
        """Unconstrained parameters of a start waveform (defaults: `start`, the paper's
        ellipse: p = 2, t_r/T = 1/6, 100 V, 3 ms)."""
        c = self.constraints
        p0, r0, V0, T0 = self.start
        p = p0 if p is None else p
        rise = r0 if rise is None else rise
        V_max = V0 if V_max is None else V_max
        T = c.period if c.period is not None else (T0 if T is None else T)
        V_max = min(V_max, c.v_limit * (1 - 1e-3))
        lo, hi = self.p_bounds
        theta = {
            "p": jnp.asarray(_unbounded(math.log(p), math.log(lo), math.log(hi))),
            "rise": jnp.asarray(_unbounded(rise, *self.rise_bounds)),
            "V_max": jnp.asarray(_unbounded(V_max, 0.0, c.v_limit)),
        }
        theta.update(self._period_theta(T))
        return _f64(theta)

    def _values(self, theta):
        c = self.constraints
        lo, hi = self.p_bounds
        p0, r0, V0, _ = self.start
        p = jnp.exp(_bounded(theta["p"], math.log(lo), math.log(hi)))
        rise = _bounded(theta["rise"], *self.rise_bounds)
        V_max = _bounded(theta["V_max"], 0.0, c.v_limit)
        T = self.period(theta)
        if "p" in self.fixed:
            p = jnp.asarray(p0)
        if "rise" in self.fixed:
            rise = jnp.asarray(r0)
        if "V_max" in self.fixed:
            V_max = jnp.asarray(min(V0, c.v_limit))
        if self.slew_limited:
            p = jnp.asarray(1.0)
            S = c.slew_limit
            V_max = jnp.minimum(V_max, S * T * jnp.minimum(rise, 1.0 - rise))
        return p, rise, V_max, T

    def waveform(self, theta) -> Superellipse:
        p, rise, V_max, T = self._values(theta)
        return Superellipse(V_max=V_max, T=T, t_r=rise * T, p=p, direction=self.orientation)

    @property
    def orientation(self) -> str:
        """The waveform's own direction (``direction``, or its opposite if mirrored)."""
        if not self.mirrored:
            return self.direction
        return "backward" if self.direction == "forward" else "forward"

    def describe(self, theta) -> dict:
        p, rise, V_max, T = (float(x) for x in self._values(theta))
        return {
            "p": p,
            "rise_fraction": rise,
            "t_r": rise * T,
            "V_max": V_max,
            "T": T,
            "orientation": self.orientation,
        }

    def summary(self, theta) -> dict:
        return {k: v for k, v in self.describe(theta).items() if k != "orientation"}


def _refine_extremum(f1, f2, t, iters=3):
    # Newton steps on f1(t) = 0 (a stationary point of the function whose slope is f1).
    for _ in range(iters):
        d2 = f2(t)
        t = t - jnp.where(jnp.abs(d2) > 0, f1(t) / jnp.where(jnp.abs(d2) > 0, d2, 1.0), 0.0)
    return t


class FreeformFamily(AbstractFamily):
    r"""Smooth periodic drives: a K-harmonic Fourier shape $g$ normalised to
    $V = V_{min} + A\,(g - g_{min})/(g_{max} - g_{min})$.

    ``theta = {"a": (K,), "b": (K,), "amp": (), ["logT": ()]}``;
    $A = (V_{lim} - V_{min})\,\sigma(\text{amp})$ (or the fixed `span`), capped by the slew limit
    ($\max|dV/dt| = A \max|g'| / (g_{max} - g_{min})$). The extrema are found on an
    `n_grid` grid and refined by Newton steps on the analytic derivatives.
    """

    K: int = eqx.field(static=True, default=16)
    n_grid: int = eqx.field(static=True, default=1024)
    span: float | None = eqx.field(static=True, default=None)  # fix A [V] (else free)

    def _upper(self):
        return self.constraints.v_limit

    def init(self, start: AbstractWaveform | None = None, V_span: float = 100.0) -> dict:
        """Start from the K-harmonic projection of `start` (default: the paper's
        ellipse in this family's direction, 100 V), rescaled to span
        ``[v_min, v_min + V_span]`` (V_span capped by the amplitude limit)."""
        from .waveforms import ellipse

        c = self.constraints
        T = c.period if c.period is not None else 3e-3
        if start is None:
            start = ellipse(self.direction, V_max=100.0, T=T, t_r=T / 6)
        T = float(start.period) if c.period is None else c.period
        f = fourier_fit(start, self.K)
        g = np.asarray(f.voltage(np.linspace(0, float(f.T), 4096, endpoint=False))) - float(f.a0)
        R = float(g.max() - g.min())
        span = self._upper() - c.v_min
        V_span = min(V_span, span * (1 - 1e-3))
        theta = {
            "a": jnp.asarray(np.asarray(f.a) / R),
            "b": jnp.asarray(np.asarray(f.b) / R),
            "amp": jnp.asarray(_logit(V_span / span)),
        }
        theta.update(self._period_theta(T))
        return _f64(theta)

    def _shape_extrema(self, a, b, T):
        g = Fourier(0.0, a, b, T)
        t = jnp.arange(self.n_grid, dtype=float) * T / self.n_grid
        G = g.derivatives(t, 0)
        G1 = g.derivatives(t, 1)

        def d(order):
            return lambda x: g.derivatives(x, order)

        t_min = _refine_extremum(d(1), d(2), t[jnp.argmin(G)])
        t_max = _refine_extremum(d(1), d(2), t[jnp.argmax(G)])
        gmin = jnp.minimum(g.derivatives(t_min, 0), jnp.min(G))
        gmax = jnp.maximum(g.derivatives(t_max, 0), jnp.max(G))
        t_s = _refine_extremum(d(2), d(3), t[jnp.argmax(jnp.abs(G1))])
        s_max = jnp.maximum(jnp.abs(g.derivatives(t_s, 1)), jnp.max(jnp.abs(G1)))
        return gmin, gmax, s_max

    def _values(self, theta):
        c = self.constraints
        T = self.period(theta)
        a, b = theta["a"], theta["b"]
        gmin, gmax, s_max = self._shape_extrema(a, b, T)
        R = gmax - gmin
        A = (self._upper() - c.v_min) * jax.nn.sigmoid(theta["amp"])
        if self.span is not None:
            A = jnp.asarray(min(float(self.span), self._upper() - c.v_min))
        if c.slew_limit is not None:
            A = jnp.minimum(A, c.slew_limit * R / s_max)
        return a, b, gmin, R, A, T

    def waveform(self, theta) -> Fourier:
        c = self.constraints
        a, b, gmin, R, A, T = self._values(theta)
        k = A / R
        return Fourier(c.v_min - k * gmin, k * a, k * b, T)

    def describe(self, theta) -> dict:
        w = self.waveform(theta)
        _, _, _, _, A, T = self._values(theta)
        return {
            "K": self.K,
            "T": float(T),
            "V_span": float(A),
            "a0": float(w.a0),
            "a": np.asarray(w.a).tolist(),
            "b": np.asarray(w.b).tolist(),
        }

    def summary(self, theta) -> dict:
        _, _, _, _, A, T = self._values(theta)
        return {"T": float(T), "V_span": float(A)}


def make_family(
    name: str, direction: str = "forward", constraints: Constraints | None = None, **kwargs
) -> AbstractFamily:
    """``"superellipse"`` or ``"freeform"``, with the given direction and constraints."""
    _sign(direction)
    constraints = Constraints() if constraints is None else constraints
    if name == "superellipse":
        fam = SuperellipseFamily(constraints=constraints, direction=direction, **kwargs)
        if fam.slew_limited:
            warnings.warn(
                "superellipse family under a slew limit: every p != 1 has a vertical "
                "segment, so the family is restricted to triangles (p = 1) with "
                "V_max <= slew_limit * min(t_r, T - t_r)",
                stacklevel=2,
            )
        return fam
    if name == "freeform":
        return FreeformFamily(constraints=constraints, direction=direction, **kwargs)
    raise DesignError(f"unknown family {name!r}: choose 'superellipse' or 'freeform'")
