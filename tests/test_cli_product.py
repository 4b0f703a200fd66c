"""The ``idm`` command line as a product: fast help, --version, exit codes (2 usage,
1 failure), outputs checked before any work, progress, reports that record their
making. No wall-clock bound here: benchmarks/bench_cli_startup.py measures start-up."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest

import idm_jax as I
from idm_jax import io, synth
from idm_jax.cli import main

ROOT = Path(__file__).resolve().parent.parent
_PROBE = (
    "import runpy, sys\n"
    "sys.argv = ['idm'] + sys.argv[1:]\n"
    "code = 0\n"
    "try:\n"
    "    runpy.run_module('idm_jax', run_name='__main__')\n"
    "except SystemExit as e:\n"
    "    code = e.code or 0\n"
    "sys.stderr.write('JAX_IMPORTED %s\\n' % ('jax' in sys.modules))\n"
    "sys.exit(code)\n"
)


def _idm(*args, cwd=ROOT):
    """`idm ARGS` in a fresh process: (exit status, stdout, stderr, jax imported?)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run(
        [sys.executable, "-c", _PROBE, *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        timeout=300,
    )
    flag = [ln for ln in r.stderr.splitlines() if ln.startswith("JAX_IMPORTED")]
    err = "\n".join(ln for ln in r.stderr.splitlines() if not ln.startswith("JAX_IMPORTED"))
    return r.returncode, r.stdout, err, bool(flag) and flag[-1].endswith("True")


# --- fast start-up: nothing heavy before a command runs -----------------------


def test_help_lists_the_commands_without_importing_jax():
    rc, out, err, jax_loaded = _idm("--help")
    assert rc == 0, err
    for cmd in (
        "simulate",
        "simulate-fixed",
        "reproduce",
        "identify",
        "optimize-waveform",
        "diagnose",
        "sweep",
    ):
        assert cmd in out
    assert not jax_loaded  # the start-up cost is JAX's import (seconds): never for --help


def test_import_idm_jax_is_lazy_and_still_turns_on_float64():
    code = (
        "import sys, idm_jax\n"
        "assert 'jax' not in sys.modules, 'import idm_jax imported jax'\n"
        "import jax\n"
        "assert jax.config.read('jax_enable_x64')\n"
        "assert idm_jax.IDMParams().k_p.dtype.name == 'float64'\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    r = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**env, "PYTHONPATH": str(ROOT)},
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]


def test_the_lazy_exports_match_what_static_tools_see():
    tree = ast.parse((ROOT / "idm_jax" / "__init__.py").read_text())
    static = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            for imp in node.body:
                if isinstance(imp, ast.ImportFrom):
                    static |= {a.asname or a.name for a in imp.names}
    lazy = set(I._WHERE) | set(I._SUBMODULES)
    assert static == lazy
    for name in sorted(lazy):
        assert getattr(I, name) is not None, name
    # idm_jax.fit is the fitting module (its function is idm_jax.fit.fit), the same
    # object whether it was reached as an attribute or imported
    import idm_jax.fit  # noqa: F401

    assert I.fit is sys.modules["idm_jax.fit"] and callable(I.fit.fit)
    assert callable(I.identify) and I.identification.identify is I.identify


def test_idm_alone_prints_the_help():
    rc, out, err, jax_loaded = _idm()
    assert rc == 0
    assert "usage: idm" in out and "simulate" in out
    assert not jax_loaded


def test_version_comes_from_the_package_metadata():
    rc, out, err, jax_loaded = _idm("--version")
    assert rc == 0
    assert out.strip() == f"idm (idm_jax) {version('idm_jax')}"
    assert not jax_loaded


def test_a_bad_flag_is_a_usage_error_without_jax():
    rc, out, err, jax_loaded = _idm("simulate", "--out", "x.csv", "--no-such-flag")
    assert rc == 2 and "unrecognized arguments" in err
    assert not jax_loaded
    rc, out, err, jax_loaded = _idm("frobnicate")
    assert rc == 2 and "invalid choice" in err


def test_help_texts_are_complete_and_formatted():
    rc, out, _, _ = _idm("reproduce", "--help")
    assert rc == 0 and "9.4 %" in out and "%%" not in out
    rc, out, _, _ = _idm("simulate-fixed", "--help")
    assert rc == 0
    entries = {}  # option -> its help text (the help column, continuation lines joined)
    for ln in out.splitlines():
        if ln.startswith("  -"):
            key = ln.split()[0]
            entries[key] = ln
        elif ln.startswith("    ") and entries:
            entries[key] += ln
    for opt, words in (
        ("--dt-save", "sample spacing"),
        ("--out", "output CSV"),
        ("--force", "overwrite"),
    ):
        assert words in " ".join(entries[opt].split()), (opt, entries.get(opt))


# --- exit codes: 2 for usage, 1 for a failure of the work --------------------


def test_usage_errors_exit_2_and_runtime_failures_exit_1(tmp_path, capsys, monkeypatch):
    out = tmp_path / "x.csv"
    assert main(["simulate", "--cycles", "0", "--out", str(out)]) == 2
    assert main(["simulate", "--rise", "4e-3", "--out", str(out)]) == 2  # bad waveform
    capsys.readouterr()

    def failing_solve(*a, **k):
        raise I.SimulationError("the ODE solver failed (max_steps reached)")

    monkeypatch.setattr(I, "simulate", failing_solve)
    assert main(["simulate", "--cycles", "1", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("idm simulate: error:") and "solver" in err[0]
    assert not out.exists()

    def failing_work(*a, **k):  # an error raised once the work has started is a failure
        raise ValueError("a NaN in the state")

    monkeypatch.setattr(I, "simulate", failing_work)
    assert main(["simulate", "--cycles", "1", "--out", str(out)]) == 1
    assert "NaN" in capsys.readouterr().err


# --- outputs checked before any work -------------------------------------------


def _forbid(monkeypatch, *targets):
    def no_work(*a, **k):
        raise AssertionError("the work started before the outputs were checked")

    for mod, name in targets:
        monkeypatch.setattr(mod, name, no_work)


def test_simulate_refuses_to_write_over_its_input_or_into_a_file(tmp_path, capsys, monkeypatch):
    _forbid(monkeypatch, (I, "simulate"))
    wave = tmp_path / "wave.csv"
    wave.write_text("t,V\n0,0\n0.001,50\n0.002,0\n")
    rc = main(["simulate", "--waveform-file", str(wave), "--out", str(wave), "--force"])
    assert rc == 2 and "input" in capsys.readouterr().err
    assert wave.read_text().startswith("t,V\n0,0")
    (tmp_path / "afile").write_text("")
    assert main(["simulate", "--out", str(tmp_path / "afile" / "x.csv")]) == 2
    assert main(["simulate", "--out", str(tmp_path)]) == 2  # a folder
    out = tmp_path / "t.csv"
    assert main(["simulate", "--out", str(out), "--report", str(out)]) == 2
    assert "different files" in capsys.readouterr().err


def test_optimize_checks_both_outputs_before_optimising(tmp_path, capsys, monkeypatch):
    import idm_jax.design as D

    _forbid(monkeypatch, (D, "optimize"), (D, "make_family"))
    rep = tmp_path / "opt.json"
    rep.write_text("{}")
    rc = main(["optimize-waveform", "--out", str(tmp_path / "w.csv"), "--report", str(rep)])
    assert rc == 2 and "refusing to overwrite" in capsys.readouterr().err
    assert rep.read_text() == "{}" and not (tmp_path / "w.csv").exists()


@pytest.fixture(scope="module")
def small_case(tmp_path_factory):
    d = tmp_path_factory.mktemp("case")
    rec = synth.measure(
        I.FixedBody(I.IDMParams()),
        I.waveforms.ellipse(V_max=10.0),
        1,
        fs=5e3,
        noise=5e-9,
        experiment="fixed_body",
        seed=3,
        name="fixed.csv",
    )
    io.write_case(d, [rec], description="a tiny case")
    return d


def test_diagnose_checks_report_and_plots_before_fitting(small_case, tmp_path, capsys, monkeypatch):
    import idm_jax.diagnose as DG

    _forbid(monkeypatch, (DG, "diagnose"))
    plots = tmp_path / "plots"
    plots.mkdir()
    (plots / "fits_and_residuals.png").write_bytes(b"old")
    report = tmp_path / "r.json"
    rc = main(["diagnose", str(small_case), "--report", str(report), "--plots", str(plots)])
    assert rc == 2 and "refusing to overwrite" in capsys.readouterr().err
    assert not report.exists() and (plots / "fits_and_residuals.png").read_bytes() == b"old"
    (plots / "fits_and_residuals.png").unlink()
    (plots / "learned_term.png").write_bytes(b"old")  # the learned term's plot too
    assert main(["diagnose", str(small_case), "--report", str(report), "--plots", str(plots)]) == 2
    rc = main(["diagnose", str(small_case), "--report", str(small_case / "fixed.csv"), "--force"])
    assert rc == 2 and "input" in capsys.readouterr().err


def test_sweep_checks_its_output_before_loading_jax(tmp_path):
    grid = tmp_path / "grid.json"
    grid.write_text(json.dumps({"grid": {"amplitude": [80, 100]}, "cycles": 1}))
    out = tmp_path / "o.csv"
    out.write_text("precious")
    rc, _, err, jax_loaded = _idm("sweep", grid, "--out", out)
    assert rc == 2 and "refusing to overwrite" in err and not jax_loaded
    assert out.read_text() == "precious"
    rc, _, err, _ = _idm("sweep", grid, "--out", grid, "--force")
    assert rc == 2 and "input" in err


# --- reports record their making; progress -------------------------------------


def test_simulate_report_records_version_and_command(tmp_path, capsys):
    out, rep = tmp_path / "t.csv", tmp_path / "t.json"
    args = [
        "simulate",
        "--cycles",
        "1",
        "--set",
        "alpha=0",
        "--out",
        str(out),
        "--report",
        str(rep),
    ]
    assert main(args) == 0
    r = json.loads(rep.read_text())
    assert r["idm_jax_version"] == version("idm_jax")
    assert r["command"] == "idm " + " ".join(args)
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert r["net_displacement_m"] == pytest.approx(data[-1, 2] - data[0, 2])


def test_reproduce_says_what_it_is_doing(tmp_path, capsys, monkeypatch):
    import idm_jax.reproduce as R

    seen = []

    def fake_write(out_dir, progress=None, meta=None, **kw):
        progress("simulating the 4 drives")
        seen.append(meta)
        raise I.SimulationError("stop here")

    monkeypatch.setattr(R, "write_reproduction", fake_write)
    assert main(["reproduce", "--out", str(tmp_path / "r")]) == 1
    err = capsys.readouterr().err
    assert "simulating the 4 drives" in err
    assert seen[0]["command"].startswith("idm reproduce") and seen[0]["idm_jax_version"]
    monkeypatch.setattr(R, "write_reproduction", fake_write)
    assert main(["reproduce", "--quiet", "--out", str(tmp_path / "r")]) == 1
    assert "simulating" not in capsys.readouterr().err


def test_run_reproduction_reports_its_stages(monkeypatch):
    import idm_jax.reproduce as R

    calls = []

    class Stop(Exception):
        pass

    def fake_simulate(*a, **k):
        calls.append(a)
        raise Stop

    monkeypatch.setattr(R, "simulate", fake_simulate)
    lines = []
    with pytest.raises(Stop):
        R.run_reproduction(cycles=4, progress=lines.append)
    assert lines and "simulating" in lines[0] and "compiles" in lines[0]
