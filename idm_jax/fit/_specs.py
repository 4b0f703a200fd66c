r"""Which names a fit frees, where each lives in the model, and its transform.

A free name is a parameter symbol of :class:`~idm_jax.IDMParams` or
``"EFFECTNAME.FIELD"`` for a field of a composed effect. The solver sees
$y = \log(\theta/s)$ for positive constants (they stay physical) and $y = \theta/s$ for
the signed Bouc-Wen `alpha`, `beta`, `gamma` and for linear effect fields; `s` is a
typical scale, so every component of `y` is O(1).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import jax.numpy as jnp
import numpy as np

from .._errors import IDMError
from .._model import IDM, FixedBody
from .._params import PARAMETER_TABLE, IDMParams

#: Bouc-Wen parameters may be signed: fitted linearly (all other symbols in log space).
SIGNED_SYMBOLS = ("alpha", "beta", "gamma")
#: Typical magnitudes of the signed symbols (the scale of their linear transform when
#: they start at zero; otherwise the start's magnitude).
SIGNED_SCALES = {"alpha": 0.1, "beta": 1e-3, "gamma": 1e-3}


class FitError(IDMError, ValueError):
    """A fit was set up wrongly (unknown name, empty data, bad start) or failed."""


@dataclasses.dataclass(frozen=True)
class Spec:
    """One free parameter: its name, where it lives, its transform and scale."""

    name: str
    effect: int  # -1: an IDMParams symbol, else the index into model.effects
    field: str
    transform: str  # "log" | "linear"
    scale: float

    def get(self, model: IDM):
        if self.effect < 0:
            return getattr(model.params, self.field)
        return getattr(model.effects[self.effect], self.field)

    def to_y(self, value):
        if self.transform == "log":
            return jnp.log(value / self.scale)
        return value / self.scale

    def from_y(self, y):
        if self.transform == "log":
            return self.scale * jnp.exp(y)
        return self.scale * y

    def dvalue_dy(self, value):
        return value if self.transform == "log" else self.scale


def as_idm(model) -> IDM:
    if isinstance(model, IDM):
        return model
    if isinstance(model, FixedBody):
        return IDM(model.params, model.effects)
    if isinstance(model, IDMParams):
        return IDM(model)
    raise FitError(f"model must be IDMParams, IDM or FixedBody, got {type(model).__name__}")


def from_idm(idm: IDM, like):
    if isinstance(like, IDM):
        return idm
    if isinstance(like, FixedBody):
        return FixedBody(idm.params, idm.effects)
    return idm.params


def make_specs(idm: IDM, free: Sequence[str]) -> tuple[Spec, ...]:
    """The :class:`Spec` of every free name, checked against the model."""
    if isinstance(free, str):
        free = (free,)
    free = tuple(free)
    if not free:
        raise FitError("no free parameters: name at least one, e.g. free=('alpha', 'beta')")
    dup = sorted({n for n in free if free.count(n) > 1})
    if dup:
        raise FitError(f"free parameter(s) named twice: {', '.join(dup)}")
    specs = []
    for name in free:
        if not isinstance(name, str):
            raise FitError(f"free parameter names must be strings, got {name!r}")
        if "." in name:
            specs.append(_effect_spec(idm, name))
            continue
        if name not in PARAMETER_TABLE:
            raise FitError(
                f"free parameter {name!r} is unknown: use the model's parameter symbols "
                f"({', '.join(PARAMETER_TABLE)}) or 'EFFECTNAME.FIELD' for an effect"
            )
        start = concrete_float(getattr(idm.params, name), name)
        if name in SIGNED_SYMBOLS:
            scale = abs(start) or SIGNED_SCALES[name]  # the start's own magnitude
            specs.append(new_spec(name, -1, name, "linear", scale, start))
        else:
            specs.append(new_spec(name, -1, name, "log", abs(PARAMETER_TABLE[name][0]), start))
    return tuple(specs)


def _effect_spec(idm: IDM, name: str) -> Spec:
    ename, field = name.split(".", 1)
    idx = [i for i, e in enumerate(idm.effects) if e.name == ename]
    if not idx:
        have = [e.name for e in idm.effects]
        raise FitError(
            f"free parameter {name!r}: the model has no effect named {ename!r} "
            f"(its effects: {have or 'none'}); compose it with IDM(params, effects=...)"
        )
    if len(idx) > 1:
        raise FitError(f"free parameter {name!r}: the model has several {ename!r} effects")
    eff = idm.effects[idx[0]]
    fields = [f.name for f in dataclasses.fields(eff)]
    if field not in fields:
        raise FitError(
            f"free parameter {name!r}: effect {ename!r} has no field {field!r} (fields: {fields})"
        )
    start = concrete_float(getattr(eff, field), name)
    info = type(eff).param_info
    if field in info:
        transform, typical = info[field]
    else:
        transform, typical = ("log" if start > 0 else "linear"), abs(start) or 1.0
    if transform not in ("log", "linear"):
        raise FitError(
            f"{type(eff).__name__}.param_info[{field!r}]: transform "
            f"{transform!r} must be 'log' or 'linear'"
        )
    return new_spec(name, idx[0], field, transform, float(typical), start)


def new_spec(name, effect, field, transform, scale, start) -> Spec:
    if transform == "log":
        if not start > 0:
            raise FitError(
                f"free parameter {name!r} starts at {start!r}, but it is fitted in log "
                f"space (it must stay positive): give it a positive start value"
            )
        scale = scale if scale > 0 else start
    elif not scale > 0:
        scale = 1.0
    return Spec(name, effect, field, transform, float(scale))


def concrete_float(x, name) -> float:
    try:
        v = float(np.asarray(x))
    except Exception as exc:
        raise FitError(f"the start value of {name!r} must be a concrete number") from exc
    if not math.isfinite(v):
        raise FitError(f"the start value of {name!r} is {v}: give a finite start")
    return v


def start_vector(specs, y0, start):
    """`y0` with the physical start values of `start` (dict or k values) put in."""
    if start is None:
        return y0
    if isinstance(start, dict):
        unknown = set(start) - {s.name for s in specs}
        if unknown:
            raise FitError(f"start names {sorted(unknown)} are not among the free parameters")
        for s in specs:
            if s.name in start and s.transform == "log" and not float(start[s.name]) > 0:
                raise FitError(f"start value of {s.name!r} must be positive (log space)")
        return jnp.asarray(
            [
                s.to_y(float(start[s.name])) if s.name in start else y0[i]
                for i, s in enumerate(specs)
            ]
        )
    start = np.asarray(start, dtype=float)
    if start.shape != (len(specs),):
        raise FitError(f"start must hold {len(specs)} physical values, got {start.shape}")
    return jnp.asarray([s.to_y(float(v)) for s, v in zip(specs, start)])
