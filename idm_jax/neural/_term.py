r"""The learned term: a small equinox MLP placed inside the IDM's vector field.

A universal differential equation: the paper's model plus $f_\theta(u)$, an MLP of a
few normalised inputs $u$, acting at one of four places (DATA.md's "where"):

| placement | class | acts as | inputs |
|---|---|---|---|
| ``main_force`` | :class:`NeuralMainForce` | a force [N] on the main body | t, x1, v1, delta, V, dV/dt |
| ``weight_force`` | :class:`NeuralWeightForce` | a force [N] on the weight | same |
| ``stroke`` | :class:`NeuralStroke` | an extra free stroke [m] of the PE (equal and opposite forces $k_p f$ on both ends) | same |
| ``measurement`` | :class:`NeuralMeasurement` | an additive correction [m] of the sensor reading | t, x, v, h |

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
FORCE_INPUTS = ("t", "x1", "v1", "delta", "V", "dVdt")
MEASUREMENT_INPUTS = ("t", "x", "v", "h")
#: physical unit of each input (for the description)
INPUT_UNITS = {"t": "s", "x1": "m", "v1": "m/s", "delta": "m", "V": "V", "dVdt": "V/s",
               "h": "m", "x": "m", "v": "m/s"}
#: what kind of physics a dependence on each input means
INPUT_KIND = {"t": "time", "x1": "position", "delta": "position", "x": "position",
              "v1": "velocity", "v": "velocity", "V": "voltage", "dVdt": "voltage_rate",
              "h": "hysteresis"}
#: output scale per placement (N for forces, m for the stroke and the sensor)
OUT_SCALE = {"main_force": 0.2, "weight_force": 0.2, "stroke": 1e-8, "measurement": 1e-8}
OUT_UNITS = {"main_force": "N", "weight_force": "N", "stroke": "m", "measurement": "m"}
#: reference voltage rate [V/s]: 100 V in the 0.5 ms rise
DVDT_REF = 2e5


def bounded_rate(dV, dt, ref=DVDT_REF):
    """$s/\\sqrt{1+s^2}$ with $s = (dV/dt)/ref$, safe where dt = 0 (infinite slope)."""
    return dV / jnp.sqrt((ref * dt) ** 2 + dV**2 + 1e-300)


def raw_inputs(placement, t, y, V, dV, dt, params):
    """The physical input vector (before normalisation) of a term at one instant."""
    if placement == "measurement":
        return jnp.stack([t, y[0], y[1], y[-1 if y.shape[0] == 3 else 4]])
    x1, v1, x2, _, h = y[0], y[1], y[2], y[3], y[4]
    delta = params.d33 * V - h - (x1 - x2)
    return jnp.stack([t, x1, v1, delta, V, bounded_rate(dV, dt)])


class AbstractNeuralTerm(AbstractEffect):
    """An MLP term of the vector field (see the module docstring)."""

    # The eqx.nn.MLP split in two: its arrays (the pytree leaves that are fitted) and
    # the rest (activations, shapes) as a static field, so the term passes through
    # jax.jit like every other effect (whose leaves are all arrays).
    weights: eqx.nn.MLP
    structure: eqx.nn.MLP = eqx.field(static=True)
    center: tuple = eqx.field(static=True)
    spread: tuple = eqx.field(static=True)
    out_scale: float = eqx.field(static=True)

    name: ClassVar[str] = "neural"
    placement: ClassVar[str] = ""
    input_names: ClassVar[tuple[str, ...]] = FORCE_INPUTS

    @property
    def mlp(self) -> eqx.nn.MLP:
        return eqx.combine(self.weights, self.structure)

    def normalise(self, u):
        return (u - jnp.asarray(self.center)) / jnp.asarray(self.spread)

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
    """A learned force [N] on the weight."""

    placement: ClassVar[str] = "weight_force"

    def core_rates(self, t, y, ye, V, dt, dV, params, dy):
        F = self._out(t, y, V, dt, dV, params)
        return dy.at[3].add(F / params.m2 * dt)


class NeuralStroke(_ForceTerm):
    """A learned extra free stroke [m] of the PE: it pushes both ends apart by k_p f."""

    placement: ClassVar[str] = "stroke"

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


TERM_CLASSES = {c.placement: c for c in (NeuralMainForce, NeuralWeightForce, NeuralStroke,
                                          NeuralMeasurement)}


def make_term(placement: str, center, spread, *, width: int = 8, depth: int = 1,
              out_scale: float | None = None, seed: int = 0) -> AbstractNeuralTerm:
    """A term at `placement` whose last layer is zero (it starts as no correction).

    `center`, `spread`: the inputs' normalisation (see :func:`input_stats`).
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
    mlp = eqx.nn.MLP(k, "scalar", width, depth, activation=jnp.tanh,
                     key=jax.random.PRNGKey(seed))
    last = mlp.layers[-1]
    mlp = eqx.tree_at(lambda m: (m.layers[-1].weight, m.layers[-1].bias), mlp,
                      (jnp.zeros_like(last.weight), jnp.zeros_like(last.bias)))
    scale = OUT_SCALE[placement] if out_scale is None else float(out_scale)
    weights, structure = eqx.partition(mlp, eqx.is_array)
    return cls(weights=weights, structure=structure, center=center, spread=spread, out_scale=scale)


def input_stats(placement: str, trajectories, t_span: float):
    """Centre and spread of a placement's inputs along simulated trajectories.

    `trajectories`: :class:`idm_jax.Trajectory` objects of the current model (stepping);
    `t_span` [s]: the longest recording's duration (t is mapped onto [-1, 1]).
    """
    from .._params import IDMParams  # noqa: F401  (params only for delta)

    cols = {n: [] for n in TERM_CLASSES[placement].input_names}
    for tr, p in trajectories:
        t = np.asarray(tr.t)
        cols["t"].append(t)
        if placement == "measurement":
            cols["x"].append(np.asarray(tr.x))
            cols["v"].append(np.asarray(tr.v1))
            cols["h"].append(np.asarray(tr.h))
            continue
        V = np.asarray(tr.V)
        cols["x1"].append(np.asarray(tr.x1))
        cols["v1"].append(np.asarray(tr.v1))
        cols["delta"].append(float(p.d33) * V - np.asarray(tr.h)
                             - (np.asarray(tr.x1) - np.asarray(tr.x2)))
        cols["V"].append(V)
        dV = np.gradient(V, t)
        cols["dVdt"].append(dV / np.sqrt(DVDT_REF**2 + dV**2))
    center, spread = [], []
    for n, c in cols.items():
        c = np.concatenate(c)
        if n == "t":
            center.append(t_span / 2)
            spread.append(t_span / 2)
            continue
        center.append(float(np.mean(c)))
        s = float(np.std(c))
        spread.append(s if s > 0 else 1.0)
    return tuple(center), tuple(spread)
