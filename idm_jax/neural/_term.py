r"""The learned term: a small equinox MLP placed inside the IDM's vector field.

A universal differential equation: the paper's model plus $f_\theta(u)$, an MLP of a
few normalised inputs $u$, acting at one of four places (the "where" of a diagnosis):

| placement | class | acts as | inputs |
|---|---|---|---|
| ``main_force`` | :class:`NeuralMainForce` | a force [N] on the main body | t, x1, v1 |
| ``weight_force`` | :class:`NeuralWeightForce` | a force [N] on the weight | t, delta, V, dV/dt |
| ``stroke`` | :class:`NeuralStroke` | an extra free stroke [m] of the PE | t, V, dV/dt, h |
| ``measurement`` | :class:`NeuralMeasurement` | a correction [m] of the reading | t, x, v, h |

(The stroke acts as equal and opposite forces $k_p f$ on both ends of the PE; the
measurement term is added to the reading.)

Each placement sees the inputs a mechanism *at that place* can depend on: a force on
the main body, its own state (track position, velocity) and time; a force on the
weight, the state of its link to the PE (compression, drive); the stroke, the PE's own
state (voltage, its rate, hysteresis); the sensor, the reading. (With every input at
every placement, a force on the main body leaned on the PE's compression, its
strongest lever, to absorb a quadratic drag: fitted well, described wrongly, and
generalising poorly to another amplitude.)

`delta` is the PE's compression $d_{33}V - h - (x_1 - x_2)$ [m] (the force it exerts is
$k_p\,\delta$), `dV/dt` enters bounded, as $s/\sqrt{1+s^2}$ with $s = \dot V/\dot V_{ref}$,
because the ellipse's slope is infinite at its end. Every input is centred and scaled
by its spread along the baseline's trajectories (:func:`input_stats`), `t` runs over
$[-1, 1]$ across the longest recording. The MLP's last layer starts at zero, so the
term starts as the paper's model (a nested extension), and its output is multiplied by
a fixed physical scale (`out_scale`) so the weights are O(1).

The force placements act through ``core_rates`` (which sees the voltage rate), so they
act in stepping runs only; the measurement correction acts in both experiments.
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._model import AbstractEffect

PLACEMENTS = ("main_force", "weight_force", "stroke", "measurement")
MAIN_INPUTS = ("t", "x1", "v1")
WEIGHT_INPUTS = ("t", "delta", "V", "dVdt")
STROKE_INPUTS = ("t", "V", "dVdt", "h")
MEASUREMENT_INPUTS = ("t", "x", "v", "h")
#: inputs of each placement
INPUTS = {
    "main_force": MAIN_INPUTS,
    "weight_force": WEIGHT_INPUTS,
    "stroke": STROKE_INPUTS,
    "measurement": MEASUREMENT_INPUTS,
}
#: every input any force placement can take (the union; the order of the columns)
FORCE_INPUTS = ("t", "x1", "v1", "delta", "V", "dVdt", "h")
#: physical unit of each input (for the description)
INPUT_UNITS = {
    "t": "s",
    "x1": "m",
    "v1": "m/s",
    "delta": "m",
    "V": "V",
    "dVdt": "V/s",
    "h": "m",
    "x": "m",
    "v": "m/s",
}
#: what kind of physics a dependence on each input means
INPUT_KIND = {
    "t": "time",
    "x1": "position",
    "delta": "position",
    "x": "position",
    "v1": "velocity",
    "v": "velocity",
    "V": "voltage",
    "dVdt": "voltage_rate",
    "h": "hysteresis",
}
#: output scale per placement (N for forces, m for the stroke and the sensor)
OUT_SCALE = {"main_force": 0.2, "weight_force": 0.2, "stroke": 1e-8, "measurement": 1e-8}
OUT_UNITS = {"main_force": "N", "weight_force": "N", "stroke": "m", "measurement": "m"}
#: reference voltage rate [V/s]: 100 V in the 0.5 ms rise
DVDT_REF = 2e5


def bounded_rate(dV, dt, ref=DVDT_REF):
    """$s/\\sqrt{1+s^2}$ with $s = (dV/dt)/ref$, safe where dt = 0 (infinite slope)."""
    return dV / jnp.sqrt((ref * dt) ** 2 + dV**2 + 1e-300)


def input_columns(names, *, t, x1, v1, x2, h, V, rate, d33, x=None, xp=jnp):
    """The named inputs (stacked on axis 0) from the states; works on scalars (one
    instant, ``xp=jnp``) and on arrays along a trajectory (``xp=np``)."""
    cols = {
        "t": t,
        "x1": x1,
        "v1": v1,
        "h": h,
        "V": V,
        "dVdt": rate,
        "x": x1 if x is None else x,
        "v": v1,
    }
    if "delta" in names:
        cols["delta"] = d33 * V - h - (x1 - x2)
    return xp.stack([cols[n] for n in names])


def raw_inputs(placement, t, y, V, dV, dt, params):
    """The physical input vector (before normalisation) of a force/stroke term at one
    instant."""
    return input_columns(
        INPUTS[placement],
        t=t,
        x1=y[0],
        v1=y[1],
        x2=y[2],
        h=y[4],
        V=V,
        rate=bounded_rate(dV, dt),
        d33=params.d33,
    )


class AbstractNeuralTerm(AbstractEffect):
    """An MLP term of the vector field (see the module docstring)."""

    # The eqx.nn.MLP split in two: its arrays (the pytree leaves that are fitted) and
    # the rest (activations, shapes) as a static field, so the term passes through
    # jax.jit like every other effect (whose leaves are all arrays).
    weights: eqx.nn.MLP
    structure: eqx.nn.MLP = eqx.field(static=True)
    # the inputs' normalisation: array leaves (not static), so that cases with the same
    # shapes but other trajectories reuse the compiled fit (they are never fitted: the
    # fit moves `weights` only)
    center: jax.Array
    spread: jax.Array
    out_scale: float = eqx.field(static=True)

    name: ClassVar[str] = "neural"
    placement: ClassVar[str] = ""
    input_names: ClassVar[tuple[str, ...]] = MAIN_INPUTS

    @property
    def mlp(self) -> eqx.nn.MLP:
        return eqx.combine(self.weights, self.structure)

    def normalise(self, u):
        return (u - self.center) / self.spread

    def value(self, u_raw):
        """The term's output in physical units for a raw input vector."""
        return self.out_scale * self.mlp(self.normalise(u_raw))

    def report(self) -> dict[str, float]:
        return {}


class _ForceTerm(AbstractNeuralTerm):
    def _out(self, t, y, V, dt, dV, params):
        return self.value(raw_inputs(self.placement, t, y, V, dV, dt, params))


class NeuralMainForce(_ForceTerm):
    """A learned force [N] on the main body."""

    placement: ClassVar[str] = "main_force"

    def core_rates(self, t, y, ye, V, dt, dV, params, dy):
        F = self._out(t, y, V, dt, dV, params)
        return dy.at[1].add(F / params.m1 * dt)


class NeuralWeightForce(_ForceTerm):
    """A learned force [N] in the weight's mount: F on the weight and -F on the main body
    (the weight is mounted on the PE, so a force in its mount — play, a nonlinear
    stiffness — acts between the two, like the PE's own force)."""

    placement: ClassVar[str] = "weight_force"
    input_names: ClassVar[tuple[str, ...]] = WEIGHT_INPUTS

    def core_rates(self, t, y, ye, V, dt, dV, params, dy):
        F = self._out(t, y, V, dt, dV, params)
        return dy.at[3].add(F / params.m2 * dt).at[1].add(-F / params.m1 * dt)


class NeuralStroke(_ForceTerm):
    """A learned extra free stroke [m] of the PE: it pushes both ends apart by k_p f."""

    placement: ClassVar[str] = "stroke"
    input_names: ClassVar[tuple[str, ...]] = STROKE_INPUTS

    def core_rates(self, t, y, ye, V, dt, dV, params, dy):
        F = params.k_p * self._out(t, y, V, dt, dV, params)
        return dy.at[1].add(F / params.m1 * dt).at[3].add(-F / params.m2 * dt)


class NeuralMeasurement(AbstractNeuralTerm):
    """A learned additive correction [m] of the displacement sensor's reading."""

    placement: ClassVar[str] = "measurement"
    input_names: ClassVar[tuple[str, ...]] = MEASUREMENT_INPUTS
    acts_on_fixed_body: ClassVar[bool] = True

    def measure(self, t, x, y, ye, params):
        u = jnp.stack([t, x, y[1], y[-1 if y.shape[0] == 3 else 4]])
        return x + self.value(u)


TERM_CLASSES = {
    c.placement: c for c in (NeuralMainForce, NeuralWeightForce, NeuralStroke, NeuralMeasurement)
}


#: axis-aligned start: each input gets this many hidden units, tanh(+-(u_i - b)) at
#: these offsets b (in units of the input's spread)
AXIS_OFFSETS = (-1.0, 0.0, 1.0)
#: scale of the random cross weights (every other input) of an axis-aligned unit
CROSS_SCALE = 0.05


def make_term(
    placement: str,
    center,
    spread,
    *,
    width: int | None = None,
    depth: int = 1,
    out_scale: float | None = None,
    seed: int = 0,
    init: str = "axis",
) -> AbstractNeuralTerm:
    """A term at `placement` whose last layer is zero (it starts as no correction).

    `center`, `spread`: the inputs' normalisation (see :func:`input_stats`).
    `init`: ``"axis"`` (default) starts every hidden unit of the first layer as a
    function of mostly *one* input, ``tanh(u_i - b)`` at the offsets
    :data:`AXIS_OFFSETS` (cross weights to the other inputs :data:`CROSS_SCALE` times a
    random normal), so that at the start the term is an additive model
    ``sum_i g_i(u_i)``: the score test then ranks placements by smooth functions of
    single physical inputs, the first Gauss-Newton steps find the input that explains
    the data, and the fit learns interactions (e.g. ``t V``) from there.
    ``"random"``: equinox's default (every unit mixes every input). `width` defaults to
    ``len(AXIS_OFFSETS) * n_inputs`` for ``"axis"``, 8 for ``"random"``.
    """
    if placement not in TERM_CLASSES:
        raise ValueError(f"placement {placement!r} is unknown: use one of {PLACEMENTS}")
    cls = TERM_CLASSES[placement]
    k = len(cls.input_names)
    center, spread = tuple(float(c) for c in center), tuple(float(s) for s in spread)
    if len(center) != k or len(spread) != k:
        raise ValueError(f"{placement}: center/spread need {k} values ({cls.input_names})")
    if not all(s > 0 and np.isfinite(s) for s in spread):
        raise ValueError(f"{placement}: every input spread must be positive, got {spread}")
    if init not in ("axis", "random"):
        raise ValueError(f"init must be 'axis' or 'random', got {init!r}")
    if width is None:
        width = len(AXIS_OFFSETS) * k if init == "axis" else 8
    key, sub = jax.random.split(jax.random.PRNGKey(seed))
    mlp = eqx.nn.MLP(k, "scalar", width, depth, activation=jnp.tanh, key=key)
    if init == "axis":
        rng = np.random.default_rng(seed)
        W = CROSS_SCALE * rng.standard_normal((width, k))
        b = np.zeros(width)
        for j in range(width):
            i, o = j % k, AXIS_OFFSETS[(j // k) % len(AXIS_OFFSETS)]
            W[j, i] = 1.0
            b[j] = -o
        first = mlp.layers[0]
        mlp = eqx.tree_at(
            lambda m: (m.layers[0].weight, m.layers[0].bias),
            mlp,
            (jnp.asarray(W, dtype=first.weight.dtype), jnp.asarray(b, dtype=first.bias.dtype)),
        )
    last = mlp.layers[-1]
    mlp = eqx.tree_at(
        lambda m: (m.layers[-1].weight, m.layers[-1].bias),
        mlp,
        (jnp.zeros_like(last.weight), jnp.zeros_like(last.bias)),
    )
    scale = OUT_SCALE[placement] if out_scale is None else float(out_scale)
    weights, structure = eqx.partition(mlp, eqx.is_array)
    return cls(
        weights=weights,
        structure=structure,
        center=jnp.asarray(center, dtype=float),
        spread=jnp.asarray(spread, dtype=float),
        out_scale=scale,
    )


def input_stats(placement: str, trajectories, t_span: float):
    """Centre and spread of a placement's inputs along simulated trajectories.

    `trajectories`: (:class:`idm_jax.Trajectory`, params) pairs of the current model
    (stepping); `t_span` [s]: the longest recording's duration (t is mapped onto [-1, 1]).
    """
    names = TERM_CLASSES[placement].input_names
    cols = []
    for tr, p in trajectories:
        t = np.asarray(tr.t)
        V = np.asarray(tr.V)
        dV = np.gradient(V, t)
        x = np.asarray(tr.x)
        cols.append(
            input_columns(
                names,
                t=t,
                x1=np.asarray(tr.x1),
                v1=np.asarray(tr.v1),
                x2=np.asarray(tr.x2),
                h=np.asarray(tr.h),
                V=V,
                rate=dV / np.sqrt(DVDT_REF**2 + dV**2),
                d33=float(p.d33),
                x=x,
                xp=np,
            )
        )
    U = np.concatenate(cols, axis=1)
    center, spread = [], []
    for n, c in zip(names, U):
        if n == "t":
            center.append(t_span / 2)
            spread.append(t_span / 2)
            continue
        center.append(float(np.mean(c)))
        s = float(np.std(c))
        spread.append(s if s > 0 else 1.0)
    return tuple(center), tuple(spread)
