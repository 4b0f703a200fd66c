"""Start-up time of the ``idm`` command line (no JAX until a command runs).

Times, in fresh processes, ``idm --help``, ``idm --version``, ``idm`` alone, a
subcommand's ``--help`` and a usage error caught before any work (``idm simulate
--cycles 0``), and reports which heavy modules (jax, numpy, matplotlib) each imported.
The target is well below 1 s for all of them (``import jax`` alone takes seconds).
Timings are the minimum over repeats (the machine may be shared).

    python benchmarks/bench_cli_startup.py [--repeat 5] [--json OUT.json]

No test asserts these times (a slower CI machine would fail it); the tests check that
``idm --help`` imports no JAX instead (tests/test_cli_product.py).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CASES = {
    "idm --help": ["--help"],
    "idm --version": ["--version"],
    "idm": [],
    "idm simulate --help": ["simulate", "--help"],
    "idm simulate --cycles 0 (usage error)": ["simulate", "--cycles", "0", "--out", "{tmp}"],
}
PROBE = (
    "import runpy, sys\n"
    "sys.argv = ['idm'] + sys.argv[1:]\n"
    "try:\n"
    "    runpy.run_module('idm_jax', run_name='__main__')\n"
    "except SystemExit:\n"
    "    pass\n"
    "heavy = [m for m in ('jax', 'numpy', 'matplotlib') if m in sys.modules]\n"
    "sys.stderr.write('HEAVY ' + ','.join(heavy) + '\\n')\n"
)


def _run(args):
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    t0 = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-c", PROBE, *args], capture_output=True, text=True, env=env, cwd=ROOT
    )
    dt = time.perf_counter() - t0
    heavy = [ln for ln in r.stderr.splitlines() if ln.startswith("HEAVY")]
    return dt, (heavy[-1][6:] if heavy else "?")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    t_python = min(_time_python() for _ in range(a.repeat))
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, args in CASES.items():
            args = [x.replace("{tmp}", str(Path(tmp) / "x.csv")) for x in args]
            runs = [_run(args) for _ in range(a.repeat)]
            rows[label] = {"seconds": min(r[0] for r in runs), "heavy_imports": runs[-1][1]}
    print(f"python -c pass: {t_python:.3f} s (interpreter start-up, for scale)")
    print(f"{'command':<42} {'time [s]':>9}  heavy modules imported")
    for label, r in rows.items():
        print(f"{label:<42} {r['seconds']:9.3f}  {r['heavy_imports'] or '-'}")
    if a.json is not None:
        a.json.write_text(
            json.dumps({"python_startup_s": t_python, "commands": rows}, indent=2) + "\n"
        )
    return 0


def _time_python() -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    return time.perf_counter() - t0


if __name__ == "__main__":
    sys.exit(main())
