"""Property-based tests of the readers: any CSV or case.json either loads or raises
:class:`idm_jax.io.DataError` (never another exception), and reading writes nothing."""

from __future__ import annotations

import json
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from idm_jax import io

SETTINGS = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# --- recordings -----------------------------------------------------------------

_cells = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**400), 10**400).map(str),
    st.sampled_from(
        [
            "",
            " ",
            "nan",
            "inf",
            "-inf",
            "1e-6",
            "1e400",
            "0x10",
            "1_0",
            '"1"',
            '"',
            "a,b",
            "\x00",
            "é",
            "\ufeff",
        ]
    ),
    st.text(max_size=6),
)
_names = st.one_of(
    st.sampled_from(["t", "V", "x", "T", "volt", "x_um", " t ", "extra", ""]), st.text(max_size=4)
)


@st.composite
def csv_texts(draw):
    """Text near the recording format: comments, a header, rows (some broken)."""
    lines = draw(st.lists(st.sampled_from(["# a comment", "", "#"]), max_size=2))
    header = draw(
        st.one_of(
            st.just(["t", "V", "x"]),
            st.permutations(["t", "V", "x", "extra"]),
            st.lists(_names, min_size=0, max_size=5),
        )
    )
    lines.append(",".join(header))
    n = draw(st.integers(0, 6))
    if draw(st.booleans()):  # a plausible recording, maybe broken afterwards
        t = np.cumsum(draw(st.lists(st.floats(-1e-4, 1e-3), min_size=n, max_size=n)))
        for k in range(n):
            row = [
                repr(float(t[k])),
                repr(draw(st.floats(-300, 300))),
                repr(draw(st.floats(-1e-4, 1e-4))),
            ] + ["0"] * (len(header) - 3)
            lines.append(",".join(row[: max(len(header), 0)] if draw(st.booleans()) else row))
    else:
        for _ in range(n):
            lines.append(",".join(draw(st.lists(_cells, max_size=5))))
    return "\n".join(lines) + draw(st.sampled_from(["", "\n", "\r\n"]))


def _snapshot(folder: Path) -> dict:
    return {
        p.relative_to(folder).as_posix(): (p.read_bytes() if p.is_file() else None)
        for p in sorted(folder.rglob("*"))
    }


def _loads_or_data_error(fn, folder):
    before = _snapshot(folder)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", io.SensorRangeWarning)
        try:
            out = fn()
        except io.DataError as exc:
            assert str(exc)  # a message that says what is wrong
            out = None
    assert _snapshot(folder) == before  # reading never writes
    return out


@SETTINGS
@given(text=csv_texts())
def test_any_csv_text_loads_or_raises_data_error(text):
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "rec.csv"
        f.write_text(text, encoding="utf-8")
        rec = _loads_or_data_error(lambda: io.read_recording(f), Path(d))
        if rec is not None:  # what loads is a valid recording
            assert rec.t.size >= 2 and np.all(np.diff(rec.t) > 0)
            assert np.all(np.isfinite(rec.V)) and np.all(np.abs(rec.V) <= io.V_LIMIT)


@SETTINGS
@given(data=st.binary(max_size=200))
def test_any_bytes_load_or_raise_data_error(data):
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "rec.csv"
        f.write_bytes(b"t,V,x\n" + data)
        _loads_or_data_error(lambda: io.read_recording(f), Path(d))


# --- cases ----------------------------------------------------------------------

_json = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-(10**30), 10**30),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=8),
    ),
    lambda children: st.one_of(
        st.lists(children, max_size=3), st.dictionaries(st.text(max_size=6), children, max_size=3)
    ),
    max_leaves=8,
)


def _mostly(common, rare):
    """`common` three times in four, else `rare` (hypothesis' one_of draws evenly)."""
    return st.integers(0, 3).flatmap(lambda k: common if k else rare)


_files = _mostly(
    st.sampled_from(["good.csv", "big.csv"]),
    st.one_of(
        st.sampled_from(["missing.csv", "../outside.csv", "sub", "", "good.csv\x00", "a" * 300]),
        _json,
    ),
)
_finite = st.floats(-1e3, 1e3)
_drive = _mostly(
    st.fixed_dictionaries(
        {},
        optional={
            "shape": _mostly(
                st.sampled_from(["ellipse", "triangle", "superellipse"]),
                st.one_of(st.just("sine"), _json),
            ),
            "p": _mostly(st.floats(0.1, 5), st.one_of(st.floats(), _json)),
            "direction": _mostly(
                st.sampled_from(["forward", "backward"]), st.one_of(st.just("up"), _json)
            ),
            "V_max": _mostly(
                st.floats(-300, 300),
                st.one_of(st.integers(-(10**400), 10**400), st.floats(), _json),
            ),
            "T": _mostly(st.floats(1e-4, 1e-2), st.one_of(st.floats(), _json)),
            "t_r": _mostly(st.floats(0, 1e-2), st.one_of(st.floats(), _json)),
            "cycles": _mostly(st.integers(-2, 20), _json),
        },
    ),
    _json,
)
_item = _mostly(
    st.fixed_dictionaries(
        {"file": _files},
        optional={
            "experiment": _mostly(
                st.sampled_from(["stepping", "fixed_body"]), st.one_of(st.just("bench"), _json)
            ),
            "drive": _drive,
        },
    ),
    _json,
)
_values = _mostly(_finite, st.one_of(st.floats(), st.integers(-(10**400), 10**400), _json))
_case = _mostly(
    st.fixed_dictionaries(
        {"recordings": _mostly(st.lists(_item, min_size=1, max_size=3), _json)},
        optional={
            "parameters": _mostly(
                st.dictionaries(
                    _mostly(
                        st.sampled_from(["alpha", "m1", "sigma0"]),
                        st.one_of(st.just("mass"), st.text(max_size=3)),
                    ),
                    _values,
                    max_size=3,
                ),
                _json,
            ),
            "limits": _mostly(
                st.dictionaries(
                    _mostly(
                        st.sampled_from(["V_max", "x_max"]),
                        st.one_of(st.just("I_max"), st.text(max_size=3)),
                    ),
                    _values,
                    max_size=2,
                ),
                _json,
            ),
            "description": _json,
        },
    ),
    _json,
)


def _good_csv(V_max=100.0, x_max=2e-5):
    t = np.linspace(0, 3e-3, 31)
    V = V_max * np.sin(2 * np.pi * t / 3e-3) ** 2
    x = x_max * np.sin(2 * np.pi * t / 3e-3)
    rows = zip(t.tolist(), V.tolist(), x.tolist())
    return "t,V,x\n" + "".join(f"{a!r},{b!r},{c!r}\n" for a, b, c in rows)


@SETTINGS
@given(meta=_case, raw=st.one_of(st.none(), st.text(max_size=30)))
def test_any_case_json_loads_or_raises_data_error(meta, raw):
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        case = root / "case"
        case.mkdir()
        (case / "sub").mkdir()
        (case / "good.csv").write_text(_good_csv())
        (case / "big.csv").write_text(_good_csv(V_max=280.0, x_max=4e-5))  # another rig
        (root / "outside.csv").write_text(_good_csv())
        text = raw if raw is not None else json.dumps(meta, allow_nan=True)
        (case / "case.json").write_text(text, encoding="utf-8")
        c = _loads_or_data_error(lambda: io.read_case(case), root)
        if c is not None:
            assert c.recordings and all(isinstance(r, io.Recording) for r in c.recordings)


# --- the limits of another rig ----------------------------------------------------


def _case_with(tmp_path, limits=None):
    (tmp_path / "big.csv").write_text(_good_csv(V_max=280.0, x_max=4e-5))
    meta = {"recordings": [{"file": "big.csv", "experiment": "fixed_body"}]}
    if limits is not None:
        meta["limits"] = limits
    (tmp_path / "case.json").write_text(json.dumps(meta))
    return tmp_path


def test_case_json_limits_admit_a_rig_beyond_200_V_and_25_um(tmp_path):
    case = _case_with(tmp_path)
    with pytest.raises(io.DataError, match="200 V.*limits"):
        io.read_case(case)  # the paper's rig: 280 V is beyond its amplifier
    _case_with(tmp_path, {"V_max": 300.0, "x_max": 5e-5})
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # within the stated sensor range: no warning
        c = io.read_case(case)
    assert c.limits == {"V_max": 300.0, "x_max": 5e-5}
    assert float(np.max(np.abs(c.recordings[0].V))) > 250.0
    _case_with(tmp_path, {"V_max": 300.0})  # the paper's sensor: the range warning
    with pytest.warns(io.SensorRangeWarning, match="25 um"):
        io.read_case(case)
    _case_with(tmp_path, {"V_max": 250.0, "x_max": 5e-5})
    with pytest.raises(io.DataError, match="250 V"):
        io.read_case(case)


@pytest.mark.parametrize(
    "limits, match",
    [
        ({"V_max": -1}, "positive"),
        ({"V_max": "300"}, "positive"),
        ({"I_max": 1}, "unknown"),
        ([300], "object"),
        ({"x_max": float("inf")}, "positive"),
    ],
)
def test_bad_limits_are_data_errors(tmp_path, limits, match):
    with pytest.raises(io.DataError, match=match):
        io.read_case(_case_with(tmp_path, limits))


def test_write_case_writes_limits_and_never_half_a_case(tmp_path):
    a = tmp_path / "a"
    a.mkdir()
    rec = io.read_recording(_case_with(a) / "big.csv", v_limit=300.0, sensor_range=5e-5)
    out = tmp_path / "b"
    io.write_case(out, [rec], limits={"V_max": 300.0, "x_max": 5e-5})
    assert io.read_case(out).limits == {"V_max": 300.0, "x_max": 5e-5}
    # case.json exists, the recording does not: the writer refuses before writing it
    (out / "big.csv").unlink()
    with pytest.raises(io.DataError, match="refusing to overwrite"):
        io.write_case(out, [rec])
    assert not (out / "big.csv").exists()
