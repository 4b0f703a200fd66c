"""Recordings and cases (docs/data-formats.md): every bad input raises its documented error;
synthetic measurements follow the paper's measurement chain and are reproducible."""

import json

import numpy as np
import pytest

import idm_jax as I
from idm_jax import io, synth
from idm_jax.io import DataError, SensorRangeWarning


def _write(path, text):
    path.write_text(text)
    return path


GOOD = "# a comment\nt,V,x\n0,0,0\n1e-5,1,1e-8\n2e-5,2,2e-8\n"


def test_good_recording_reads_with_comments_and_extra_columns(tmp_path):
    f = _write(tmp_path / "r.csv", "# from the rig\nt,V,x,temp\n0,0,0,20\n1e-5,1,1e-8,21\n")
    rec = io.read_recording(f)
    assert rec.comments == ["from the rig"]
    np.testing.assert_array_equal(rec.x, [0, 1e-8])
    np.testing.assert_array_equal(rec.extra["temp"], [20, 21])


@pytest.mark.parametrize(
    "text, match",
    [
        ("", "empty"),
        ("# only a comment\n", "empty"),
        ("t,V,x\n", "no data"),
        ("t,V,x\n0,0,0\n", "at least two samples"),
        ("t,V\n0,0\n1,1\n", r"missing column\(s\) x"),
        ("t,Volt,x\n0,0,0\n1e-5,1,0\n", r"did you mean 'Volt'"),
        ("T,V,x\n0,0,0\n1e-5,1,0\n", "case-sensitive"),
        ("t,V,x,x\n0,0,0,0\n1e-5,1,0,0\n", "appear twice"),
        ("t,V,x\n0,0,0\n1e-5,1\n", "row 3: expected 3 values"),
        ("t,V,x\n0,0,0\n1e-5,abc,0\n", r"row 3: column V: 'abc' is not a number"),
        ("t,V,x\n0,0,0\n2e-5,1,0\n1e-5,2,0\n", r"row 4: t is not strictly increasing"),
        ("t,V,x\n0,0,0\n1e-5,1,0\n1e-5,2,0\n", "not strictly increasing"),
        ("t,V,x\n0,0,0\n1e-5,nan,0\n", "row 3: column V holds NaN or inf"),
        ("t,V,x\n0,0,inf\n1e-5,1,0\n", "column x holds NaN or inf"),
        ("t,V,x\n0,0,0\n1e-5,50,12.5\n", "looks like micrometres"),
        ("t,V,x\n0,0,0\n1e-5,0.1,1e-8\n", "looks like kilovolts"),
        ("t,V,x\n0,0,0\n1e-5,250,1e-8\n", r"row 3: V reaches 250 V, beyond the amplifier"),
    ],
)
def test_bad_recording_raises_data_error_naming_file_row_and_fix(tmp_path, text, match):
    f = _write(tmp_path / "bad.csv", text)
    with pytest.raises(DataError, match=match) as info:
        io.read_recording(f)
    assert "bad.csv" in str(info.value)


def test_missing_recording_file_is_reported(tmp_path):
    with pytest.raises(DataError, match="no such file"):
        io.read_recording(tmp_path / "nope.csv")


def test_leaving_the_sensor_range_warns_with_the_rows(tmp_path):
    f = _write(tmp_path / "r.csv", "t,V,x\n0,0,0\n1e-5,1,3e-5\n2e-5,2,0\n")
    with pytest.warns(SensorRangeWarning, match=r"1 sample\(s\).*rows 3\.\.3"):
        io.read_recording(f)


def _case(tmp_path, meta, files=("r.csv",)):
    d = tmp_path / "case"
    d.mkdir(exist_ok=True)
    for name in files:
        _write(d / name, GOOD)
    (d / "case.json").write_text(meta if isinstance(meta, str) else json.dumps(meta))
    return d


@pytest.mark.parametrize(
    "meta, match",
    [
        ("{not json", "malformed JSON at line 1"),
        ("[1, 2]", "top level must be an object"),
        ({"recordings": []}, "non-empty list"),
        ({"recordings": [{"file": "missing.csv"}]}, "does not exist"),
        ({"recordings": [{"file": "../outside.csv"}]}, "outside the case folder; refusing"),
        ({"recordings": [{"file": "/etc/passwd"}]}, "outside the case folder; refusing"),
        ({"recordings": [{"file": "r.csv", "experiment": "clamped"}]}, "unknown experiment"),
        ({"recordings": [{"file": "r.csv"}], "parameters": {"alhpa": 1}}, "unknown parameter"),
        ({"recordings": [{"file": "r.csv", "drive": {"shape": "square"}}]}, "drive is invalid"),
        ({"recordings": [{"file": "r.csv", "drive": {"V_max": 500}}]}, "drive is invalid"),
        ({"recordings": [{"file": "r.csv"}, {"file": "r.csv"}]}, "second time"),
        ({"recordings": [{"experiment": "stepping"}]}, "needs a 'file'"),
    ],
)
def test_bad_case_raises_data_error(tmp_path, meta, match):
    _write(tmp_path / "outside.csv", GOOD)
    d = _case(tmp_path, meta)
    with pytest.raises(DataError, match=match):
        io.read_case(d)


def test_case_without_case_json_or_not_a_folder(tmp_path):
    with pytest.raises(DataError, match="no case.json"):
        io.read_case(tmp_path)
    with pytest.raises(DataError, match="not a folder"):
        io.read_case(tmp_path / "nothing")


def test_writers_never_overwrite_an_input(tmp_path):
    d = _case(tmp_path, {"recordings": [{"file": "r.csv", "experiment": "fixed_body"}]})
    case = io.read_case(d)
    rec = case.recordings[0]
    assert rec.experiment == "fixed_body"
    before = (d / "r.csv").read_text()
    with pytest.raises(DataError, match="refusing to overwrite"):
        io.write_recording(d / "r.csv", rec)
    with pytest.raises(DataError, match="input file"):
        io.write_recording(d / "r.csv", rec, overwrite=True, protect=[d / "r.csv"])
    with pytest.raises(DataError, match="refusing to overwrite"):
        io.write_case(d, [rec])
    assert (d / "r.csv").read_text() == before


def test_synthetic_recording_roundtrips_and_follows_the_measurement_chain(tmp_path):
    w = I.waveforms.ellipse()
    kw = dict(fs=50e3, noise=3e-9, experiment="fixed_body", name="fx.csv")
    rec = synth.measure(I.IDMParams(alpha=0.5, beta=0.01, gamma=0.0), w, 1, seed=7, **kw)
    again = synth.measure(I.IDMParams(alpha=0.5, beta=0.01, gamma=0.0), w, 1, seed=7, **kw)
    other = synth.measure(I.IDMParams(alpha=0.5, beta=0.01, gamma=0.0), w, 1, seed=8, **kw)
    np.testing.assert_array_equal(rec.x, again.x)  # seeded: reproducible
    assert not np.array_equal(rec.x, other.x)
    # 10 nm sensor quantum and 12-bit command over +-200 V
    np.testing.assert_allclose(rec.x / 10e-9, np.round(rec.x / 10e-9), atol=1e-6)
    lsb = 400.0 / 2**12
    np.testing.assert_allclose(rec.V / lsb, np.round(rec.V / lsb), atol=1e-9)
    assert np.max(np.abs(rec.V - np.asarray(w.voltage(rec.t)))) <= lsb / 2 + 1e-12
    io.write_case(tmp_path / "c", [rec], description="synthetic")
    back = io.read_case(tmp_path / "c").recordings[0]
    np.testing.assert_array_equal(back.x, rec.x)
    np.testing.assert_array_equal(back.t, rec.t)
    assert back.drive == rec.drive and back.experiment == "fixed_body"


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"fs": 0.0}, "sampling rate"),
        ({"noise": -1e-9}, "noise"),
        ({"noise": 2.0}, "in metres"),
        ({"experiment": "clamped"}, "unknown"),
        ({"quantum": -1.0}, "quantum"),
    ],
)
def test_synth_rejects_an_impossible_measurement_chain(kw, match):
    with pytest.raises(ValueError, match=match):
        synth.measure(I.IDMParams(), I.waveforms.ellipse(), 1, **kw)


def test_synth_warns_when_the_sensor_range_clips():
    # a PE with 40 um free stroke at 200 V: the 25 um sensor clips the top of the stroke
    with pytest.warns(SensorRangeWarning, match="clipped"):
        rec = synth.measure(
            I.IDMParams(alpha=0.0, d33=2e-7),
            I.waveforms.triangle(V_max=200.0),
            1,
            fs=20e3,
            experiment="fixed_body",
            noise=0.0,
        )
    assert np.max(np.abs(rec.x)) == pytest.approx(25e-6)


def _triangle_case(tmp_path, V_max, periods):
    """A slow fixed-body record of a kilovolt triangle drive (another rig)."""
    dt, T = 2.5e-3, 1.0
    t = np.arange(int(round(periods * T / dt)) + 1) * dt
    V = V_max * (2 / np.pi) * np.arcsin(np.sin(2 * np.pi * t / T + 0.4))
    lines = ["t,V,x"] + [f"{a:.6g},{b:.6g},{1e-12 * b:.6e}" for a, b in zip(t, V)]
    (tmp_path / "loop.csv").write_text("\n".join(lines) + "\n")
    meta = {"recordings": [{"file": "loop.csv", "experiment": "fixed_body"}]}
    meta["limits"] = {"V_max": 1.1 * V_max}
    (tmp_path / "case.json").write_text(json.dumps(meta))
    return T


def test_a_case_with_its_own_amplifier_limit_builds_its_drive_within_that_limit(tmp_path):
    _triangle_case(tmp_path, 1400.0, 3)
    rec = io.read_case(tmp_path).recordings[0]
    assert rec.v_limit == pytest.approx(1540.0)
    mid = 0.5 * (rec.t[5:50] + rec.t[6:51])  # a held sample holds until the next
    np.testing.assert_allclose(rec.waveform("held").voltage(mid), rec.V[5:50], rtol=1e-9)
    np.testing.assert_allclose(rec.waveform("linear").voltage(rec.t[5:50]), rec.V[5:50])
    # the same samples against the paper's +-200 V amplifier are refused, with the fix
    with pytest.raises(I.waveforms.WaveformError, match="v_limit"):
        I.waveforms.held(rec.t, rec.V)


@pytest.mark.parametrize("periods", [1.0, 1.3, 1.7, 3.0])
def test_the_drive_period_is_found_in_records_of_one_period_or_a_few(tmp_path, periods):
    T = _triangle_case(tmp_path, 1000.0, periods)
    rec = io.read_case(tmp_path).recordings[0]
    assert rec.period() == pytest.approx(T, rel=0.04 if periods < 2 else 0.005)  # a sample
