r"""The stepping model: the paper's IDM plus any composed effects.

:class:`IDM` holds the parameters and a tuple of effects (each an
:class:`AbstractEffect`: extra states, extra forces, a transformation of the voltage
the PE sees, of the friction parameters, or of the measurement). With no effects it
is exactly the model of docs/model.md. Effects reduce to the paper's model at their null
parameters, which makes the extended models nested.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._hysteresis import bouc_wen_rate
from ._params import IDMParams
from ._vector_field import FIXED_STATE_SCALE, STATE_SCALE, fixed_body_rates, idm_rates
from .waveforms import Drive


class AbstractEffect(eqx.Module):
    """One physical effect left out of the paper's model (the vocabulary of docs/data-formats.md).

    Override only the hooks the effect needs; every default is the identity. `y` is
    the core state $(x_1, v_1, x_2, v_2, h, z)$, `ye` this effect's own states.

    **The fitting contract** (read by :func:`idm_jax.fit.fit` and
    :func:`idm_jax.diagnose.diagnose`), declared here with defaults so that callers
    never probe for it: `param_info` (field -> (``"log"`` | ``"linear"``, typical
    scale): how the fitter parametrises the field), `probe` (field -> step from the
    null value for the score test's finite difference), `probe_shapes` (other values of
    the effect's shape fields at which the score test also takes that difference: for a
    response far from linear in its shape, such as a resonance), `fit_fields` (the fields freed
    in a refit; empty: those of `probe`), `units` (field or derived quantity -> unit)
    and :meth:`report` (the values the diagnosis report gives). An effect that
    declares none of them still simulates; it is just not a candidate of the score
    test.
    """

    name: ClassVar[str] = "effect"
    n_states: ClassVar[int] = 0
    state_scale: ClassVar[tuple[float, ...]] = ()
    # Whether the effect also acts in the fixed-body rig (eq. 6): effects of the PE, the
    # amplifier and the sensor do; effects on the main body or the track do not.
    acts_on_fixed_body: ClassVar[bool] = False
    param_info: ClassVar[dict[str, tuple[str, float]]] = {}
    probe: ClassVar[dict[str, float]] = {}
    probe_shapes: ClassVar[tuple[dict[str, float], ...]] = ()
    fit_fields: ClassVar[tuple[str, ...]] = ()
    units: ClassVar[dict[str, str]] = {}

    def report(self) -> dict[str, float]:
        """The effect's values as the diagnosis report gives them, derived ones (e.g. a
        corner frequency) included. Default: every scalar numeric field."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) or eqx.is_array(v)):
                continue
            if np.ndim(v) == 0:
                out[f.name] = float(v)
        return out

    def initial_state(self, params: IDMParams) -> Float[Array, " n"]:
        return jnp.zeros(self.n_states)

    def pe_voltage(self, t, V, dt, dV, ye, params):
        """(V, dV) that the PE sees, given the commanded (V, dV)."""
        return V, dV

    def command_rates(self, t, V, dt, dV, ye, params) -> Float[Array, " n"] | None:
        """Increment of the effect's own states driven by the voltage in front of it
        (`V`, `dV`: what :meth:`pe_voltage` received; an amplifier's input). None, the
        default: :meth:`state_rates` gives them."""
        return None

    def modify_params(self, t, y, ye, V, params: IDMParams) -> IDMParams:
        """Parameters in force at this instant (friction modulation, ...)."""
        return params

    def forces(self, t, y, ye, V, params):
        """Extra forces [N] on the main body and on the weight."""
        return 0.0, 0.0

    def state_rates(self, t, y, ye, V, dt, dV, params) -> Float[Array, " n"]:
        """Increment of the effect's own states for the step (dt, dV)."""
        return jnp.zeros(self.n_states)

    def core_rates(self, t, y, ye, V, dt, dV, params, dy) -> Float[Array, " 6"]:
        """A last say on the core state's increment `dy` (default: unchanged)."""
        return dy

    def measure(self, t, x, y, ye, params):
        """The sensor's reading of the main body position x [m]."""
        return x

    def stroke(self, t, ye, V, params):
        """Extra free stroke of the PE [m] (its rest length grows by d33 V - h + this)."""
        return 0.0

    def track_velocity(self, t, y, ye, params):
        """Velocity of the track [m/s]: friction acts on v1 minus this (default: fixed)."""
        return 0.0

    def hysteresis_increment(self, t, h, ye, dt, dV, dh, params):
        """A last say on the Bouc-Wen increment `dh` for the step (dt, dV)."""
        return dh


def _own_rates(e, t, core, ye, V, dt, dV, p, fed):
    """The effect's own states' increment: :meth:`~AbstractEffect.command_rates` of the
    voltage in front of it (`fed`), else :meth:`~AbstractEffect.state_rates`."""
    r = e.command_rates(t, fed[0], dt, fed[1], ye, p)
    return e.state_rates(t, core, ye, V, dt, dV, p) if r is None else r


class AbstractDevice(eqx.Module):
    """A model of the device: the paper's parameters and a tuple of composed effects,
    with a state vector of `core_scale`'s length (the core, typical magnitudes for the
    solver's scaling) followed by each effect's own states.

    A subclass declares `core_scale`, `fixed_body` (only the effects that act on a
    fixed body take part: :attr:`AbstractEffect.acts_on_fixed_body`; the others keep
    their states at zero) and :meth:`rates`.
    """

    params: IDMParams
    effects: tuple[AbstractEffect, ...] = ()

    core_scale: ClassVar[tuple[float, ...]] = ()
    fixed_body: ClassVar[bool] = False

    def __init__(self, params: IDMParams | None = None, effects=()):
        self.params = IDMParams() if params is None else params
        self.effects = tuple(effects)

    @property
    def n_states(self) -> int:
        return len(self.core_scale) + sum(e.n_states for e in self.effects)

    @property
    def state_scale(self) -> Float[Array, " n"]:
        scales = list(self.core_scale)
        for e in self.effects:
            scales.extend(e.state_scale)
        return jnp.asarray(scales, dtype=float)

    def initial_state(self) -> Float[Array, " n"]:
        """Zero core state (rest at V = 0) followed by each effect's initial states."""
        parts = [jnp.zeros(len(self.core_scale))]
        return jnp.concatenate(parts + [e.initial_state(self.params) for e in self.effects])

    def split(self, y):
        """(core state, [each effect's states]) from the full state vector."""
        i = len(self.core_scale)
        core, out = y[:i], []
        for e in self.effects:
            out.append(y[i : i + e.n_states])
            i += e.n_states
        return core, out

    def _acts(self, e: AbstractEffect) -> bool:
        return e.acts_on_fixed_body or not self.fixed_body

    def _active(self, ext):
        """(effect, its states) of the effects that take part."""
        return [(e, ye) for e, ye in zip(self.effects, ext) if self._acts(e)]

    def _feed(self, t, V, dt, dV, active):
        """(V, dV) the PE sees after the `active` effects' transformations, and the
        voltage in front of each of them, in order (:meth:`AbstractEffect.command_rates`)."""
        fed = []
        for e, ye in active:
            fed.append((V, dV))
            V, dV = e.pe_voltage(t, V, dt, dV, ye, self.params)
        return V, dV, fed

    def _own_parts(self, t, core, ext, V, dt, dV, p, fed):
        """Each effect's own states' increment (zeros for those that do not take part)."""
        fed_in, parts = iter(fed), []
        for e, ye in zip(self.effects, ext):
            if self._acts(e):
                parts.append(_own_rates(e, t, core, ye, V, dt, dV, p, next(fed_in)))
            else:
                parts.append(jnp.zeros(e.n_states))
        return parts

    @abc.abstractmethod
    def rates(self, tau, y, d: Drive) -> Float[Array, " n"]:
        """Increment of the full state for the drive step ``d`` (phase time)."""

    def pe_voltage(self, t, y, V):
        """The voltage the PE sees (after the effects' transformations)."""
        _, ext = self.split(y)
        return self._feed(t, V, 1.0, 0.0, self._active(ext))[0]


class IDM(AbstractDevice):
    """The stepping IDM: parameters plus composed effects (none = the paper's model)."""

    core_scale: ClassVar[tuple[float, ...]] = STATE_SCALE

    def rates(self, tau, y, d: Drive) -> Float[Array, " n"]:
        core, ext = self.split(y)
        t, p, active = d.t, self.params, self._active(ext)
        V, dV, fed = self._feed(t, d.V, d.dt, d.dV, active)
        for e, ye in active:
            p = e.modify_params(t, core, ye, V, p)
        F1 = F2 = 0.0
        for e, ye in active:
            f1, f2 = e.forces(t, core, ye, V, p)
            F1, F2 = F1 + f1, F2 + f2
        if not self.effects:  # the paper's model, exactly as docs/model.md writes it
            return idm_rates(core, V, d.dt, dV, p, F1, F2)
        S = sum(e.stroke(t, ye, V, p) for e, ye in active)
        F1, F2 = F1 + p.k_p * S, F2 - p.k_p * S  # the PE pushes both ends apart
        v_track = sum(e.track_velocity(t, core, ye, p) for e, ye in active)
        dy = idm_rates(core, V, d.dt, dV, p, F1, F2, v_track=v_track)
        dh = dy[4]
        for e, ye in active:
            dh = e.hysteresis_increment(t, core[4], ye, d.dt, dV, dh, p)
        dy = dy.at[4].set(dh)
        for e, ye in active:
            dy = e.core_rates(t, core, ye, V, d.dt, dV, p, dy)
        return jnp.concatenate([dy] + self._own_parts(t, core, ext, V, d.dt, dV, p, fed))

    def measure(self, t, y):
        """What the displacement sensor reads [m]."""
        core, ext = self.split(y)
        x = core[0]
        for e, ye in self._active(ext):
            x = e.measure(t, x, core, ye, self.params)
        return x


class FixedBody(AbstractDevice):
    """The identification rig of eq. (6): main body screwed down, state (x_p, v_p, h).

    `effects` may hold the same effects as an :class:`IDM`; only those whose
    ``acts_on_fixed_body`` is true (the amplifier, the PE, the sensor) act here, the
    others keep their states at zero. With no effects it is exactly eq. (6).
    """

    core_scale: ClassVar[tuple[float, ...]] = FIXED_STATE_SCALE
    fixed_body: ClassVar[bool] = True

    def rates(self, tau, y, d: Drive):
        if not self.effects:
            return fixed_body_rates(y, d.V, d.dt, d.dV, self.params)
        core, ext = self.split(y)
        t, p, active = d.t, self.params, self._active(ext)
        V, dV, fed = self._feed(t, d.V, d.dt, d.dV, active)
        S = sum(e.stroke(t, ye, V, p) for e, ye in active)
        dy = fixed_body_rates(core, V, d.dt, dV, p, F=p.k_p * S)
        dh = dy[2]
        for e, ye in active:
            dh = e.hysteresis_increment(t, core[2], ye, d.dt, dV, dh, p)
        dy = dy.at[2].set(dh)
        return jnp.concatenate([dy] + self._own_parts(t, core, ext, V, d.dt, dV, p, fed))

    def measure(self, t, y):
        """What the displacement sensor reads of the PE end x_p [m]."""
        core, ext = self.split(y)
        x = core[0]
        for e, ye in self._active(ext):
            x = e.measure(t, x, core, ye, self.params)
        return x


class QuasiStatic(AbstractDevice):
    r"""The fixed-body rig far below the PE's resonance: state $(h, \ldots)$.

    When the drive is slow against the PE's mode ($f_p = \sqrt{k_p/m_p}/2\pi$ far
    above the drive's bandwidth, :func:`idm_jax.rig_form`), the inertia and damping
    of eq. (6) are negligible and the PE end follows its free stroke,

    $$x_p = d_{33} V - h + S,$$

    with $h$ from eq. (3) and $S$ the effects' extra stroke (creep). The model has no
    $k_p$, $m_p$ or $c_p$ and no time scale of its own: a 1 Hz record at kHz sampling
    costs a step per sample, where eq. (6) would need microsecond steps. The effects
    that act on a fixed body act here through the same hooks (the amplifier on $V$,
    creep on $S$, rate dependence on $dh$, the sensor on the reading); they see the
    core state as $(x_p, 0, h)$.
    """

    core_scale: ClassVar[tuple[float, ...]] = (1e-6,)
    fixed_body: ClassVar[bool] = True

    def _view(self, t, core, active, V):
        """(V_pe, dV-less view (x_p, 0, h)) of the rig at commanded voltage V."""
        p = self.params
        V = self._feed(t, V, 1.0, 0.0, active)[0]
        S = sum(e.stroke(t, ye, V, p) for e, ye in active)
        h = core[0]
        return V, jnp.stack([p.d33 * V - h + S, jnp.zeros_like(h), h])

    def rates(self, tau, y, d: Drive):
        core, ext = self.split(y)
        t, p, active = d.t, self.params, self._active(ext)
        V, dV, fed = self._feed(t, d.V, d.dt, d.dV, active)
        S = sum(e.stroke(t, ye, V, p) for e, ye in active)
        h = core[0]
        view = jnp.stack([p.d33 * V - h + S, jnp.zeros_like(h), h])
        dh = bouc_wen_rate(h, dV, p.alpha, p.beta, p.gamma, p.d33)
        for e, ye in active:
            dh = e.hysteresis_increment(t, h, ye, d.dt, dV, dh, p)
        parts = [jnp.stack([dh])] + self._own_parts(t, view, ext, V, d.dt, dV, p, fed)
        return jnp.concatenate(parts)

    def x_p(self, t, y, V):
        """The PE end's position [m] at commanded voltage `V`."""
        core, ext = self.split(y)
        return self._view(t, core, self._active(ext), V)[1][0]

    def pe_voltage(self, t, y, V):
        _, ext = self.split(y)
        return self._view(t, y[:1], self._active(ext), V)[0]

    def measure(self, t, y, V):
        """What the displacement sensor reads of the PE end [m] at commanded `V`."""
        core, ext = self.split(y)
        active = self._active(ext)
        _, view = self._view(t, core, active, V)
        x = view[0]
        for e, ye in active:
            x = e.measure(t, x, view, ye, self.params)
        return x
