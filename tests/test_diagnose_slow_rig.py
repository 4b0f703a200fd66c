"""`idm diagnose` on a slow fixed-body case it did not make (scipy, a creep of the
strain written from its physics, red noise) with a fit/validate split: the quasi-static
rig is chosen, the creep named with its time constant, and the held-out error falls;
the progress on stderr says how long the refits have left."""

import json
import re

import numpy as np
from independent_rig import creeping_pe

from idm_jax import io
from idm_jax.cli import main as cli_main


def test_a_concealed_creep_is_named_from_a_split_slow_record(tmp_path, capsys):
    rec = creeping_pe(T=5.0, n=1001, kappa=0.1, tau=0.25)
    case = tmp_path / "case"
    io.write_case(
        case, [rec], extra_meta={"fit_split": {"fit": [0.0, 3.5], "validate": [3.5, 5.0]}}
    )
    out = tmp_path / "report.json"
    rc = cli_main(["diagnose", str(case), "--report", str(out), "--no-learn", "--max-effects", "1"])
    assert rc == 0
    err = capsys.readouterr().err
    # before each refit: the time left for the round's refits, guessed before the first
    left = re.findall(r"refit (\d+) of (\d+): about (\d+) s left for (\d+) refit", err)
    assert left and left[0][0] == "1"
    assert all(int(n) == int(of) - int(k) + 1 for k, of, _, n in left)
    assert "guessed from the baseline's time" in err
    rep = json.loads(out.read_text())
    assert rep["rig"] == {"slow.csv": "quasi_static"}
    assert [e["effect"] for e in rep["detected"]] == ["piezo_creep"]
    tau = rep["detected"][0]["params"]["tau_c"]
    assert 0.15 < tau < 0.4  # truth 0.25 s (another parameterisation of creep)
    b, f = rep["baseline"]["validate_rmse"], rep["final"]["validate_rmse"]
    assert f < 0.3 * b
    assert f < 3 * 5e-9 * np.sqrt(1.0)  # within a few noise levels of 5 nm
