"""The code's declared contracts: one error base class, the effects' fitting contract
on AbstractEffect, plot functions that return figures, no backend switch in library
code, no probing of the effect contract with hasattr/getattr."""

from __future__ import annotations

import ast
import re
import warnings
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import idm_jax as I
from idm_jax import effects as E

PKG = Path(I.__file__).resolve().parent
EXEMPT: set[str] = set()  # modules whose checks are waived (none)


def _modules():
    for p in sorted(PKG.rglob("*.py")):
        yield p.relative_to(PKG).as_posix(), p.read_text()


# --- one error base class -------------------------------------------------------


def _error_classes():
    from idm_jax.adaptive import AdaptiveError
    from idm_jax.cli import CLIError, CLIFailure
    from idm_jax.compensator import CompensatorClipWarning
    from idm_jax.io import DataError, SensorRangeWarning
    from idm_jax.neural import NeuralError
    from idm_jax.sweep import GridError

    return [
        I.X64Error,
        I.SimulationError,
        I.DesignError,
        AdaptiveError,
        CLIError,
        CLIFailure,
        CompensatorClipWarning,
        DataError,
        SensorRangeWarning,
        NeuralError,
        GridError,
    ]


@pytest.mark.parametrize("cls", _error_classes(), ids=lambda c: c.__name__)
def test_every_error_and_warning_derives_from_IDMError(cls):
    assert issubclass(cls, I.IDMError)
    # ... and a library error keeps its standard base (`except ValueError` still works)
    if not cls.__module__.startswith("idm_jax.cli"):
        assert issubclass(cls, (ValueError, RuntimeError, UserWarning))


@pytest.mark.parametrize("name", ["FitError", "ParameterError", "WaveformError"])
def test_the_rewritten_modules_errors_derive_from_IDMError(name):
    assert issubclass(getattr(I, name), I.IDMError)


def test_no_error_class_is_left_outside_the_hierarchy():
    pattern = re.compile(r"^class (\w+(?:Error|Warning|Failure))\((.*)\):", re.M)
    outside = []
    for rel, src in _modules():
        for name, bases in pattern.findall(src):
            if "IDMError" in bases or rel in EXEMPT or rel == "_errors.py":
                continue
            # a subclass of another of the project's errors inherits the base
            if not re.search(
                r"(Error|Warning)\b",
                bases.replace("ValueError", "")
                .replace("RuntimeError", "")
                .replace("UserWarning", ""),
            ):
                outside.append(f"{rel}: {name}({bases})")
    assert not outside


def test_a_warning_is_still_a_warning():
    from idm_jax.io import SensorRangeWarning

    with pytest.warns(SensorRangeWarning):
        warnings.warn("x", SensorRangeWarning)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(I.IDMError):
            warnings.warn("x", SensorRangeWarning)


# --- the effects' fitting contract ---------------------------------------------


def test_abstract_effect_declares_the_fitting_contract_with_defaults():
    class Bare(I.AbstractEffect):
        k: float = 0.0

    for attr, default in (("param_info", {}), ("probe", {}), ("fit_fields", ()), ("units", {})):
        assert getattr(I.AbstractEffect, attr) == default
        assert getattr(Bare, attr) == default
    assert Bare(0.25).report() == {"k": 0.25}  # the default report: scalar fields


@pytest.mark.parametrize("name", E.VOCABULARY)
def test_every_library_effect_fills_the_contract(name):
    cls = E.get_effect(name)
    fields = {f for f in cls.__dataclass_fields__}
    assert cls.param_info and set(cls.param_info) <= fields
    for transform, scale in cls.param_info.values():
        assert transform in ("log", "linear") and scale > 0
    assert cls.probe and set(cls.probe) <= set(cls.param_info)
    assert set(cls.fit_fields) <= set(cls.param_info)
    rep = cls().report()
    assert set(rep) <= set(cls.units), (name, set(rep) - set(cls.units))
    assert all(isinstance(v, float) for v in rep.values())


def test_no_hasattr_probes_of_the_effect_contract():
    contract = ("param_info", "probe", "fit_fields", "units", "report")
    probe = re.compile(r"(hasattr|getattr)\([^)]*[\"'](%s)[\"']" % "|".join(contract))
    found = [
        f"{rel}: {m.group(0)}"
        for rel, src in _modules()
        if rel not in EXEMPT
        for m in probe.finditer(src)
    ]
    assert not found


# --- plotting: figures, no backend switch -----------------------------------------


def test_no_backend_switch_or_pyplot_in_library_code():
    bad = []
    for rel, src in _modules():
        if rel in EXEMPT:
            continue
        for node in ast.walk(ast.parse(src)):
            if (
                isinstance(node, ast.Call)
                and getattr(node.func, "attr", None) == "use"
                and getattr(node.func.value, "id", None) == "matplotlib"
            ):
                bad.append(f"{rel}:{node.lineno} matplotlib.use")
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] + [getattr(node, "module", None) or ""]
                if any(n == "matplotlib.pyplot" for n in names):
                    bad.append(f"{rel}:{node.lineno} imports pyplot")
    assert not bad


def test_plot_functions_return_figures(tmp_path):
    from matplotlib.figure import Figure

    from idm_jax.neural._describe import plot_term

    term = SimpleNamespace(input_names=("v1", "x1"), placement="main_force")
    recs = [SimpleNamespace(name="a.csv"), SimpleNamespace(name="b.csv")]
    U = np.random.default_rng(0).normal(size=(2, 40))
    idx = np.repeat([0, 1], 20)
    fig = plot_term(U, U[0] ** 2, idx, term, "v1", recs)
    assert isinstance(fig, Figure) and not (tmp_path / "t.png").exists()
    assert plot_term(U, U[0], idx, term, "x1", recs, tmp_path / "t.png") is not None
    assert (tmp_path / "t.png").stat().st_size > 1000
