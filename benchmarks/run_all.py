"""Run every benchmark, one after the other, and collect their output in
benchmarks/results/ (one .txt and one .json per benchmark).

    python benchmarks/run_all.py [--long] [--quick]

--quick: the small variants (a few minutes in all); --long: 1000 cycles and the
long scipy runs. bench_fit.py is run when it
exists. Every benchmark runs in its own process with the same environment, so their
compile caches and thread pools do not interfere.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--long", action="store_true")
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args(argv)
    plan = [
        ("bench_cli_startup", ["--repeat", "3"] if a.quick else []),
        ("bench_simulate", ["--long"] if a.long else []),
        ("choose_default", ["--repeats", "3"] if a.quick else []),
        ("fit_solver_cost", []),
        (
            "bench_batch",
            ["--sizes", "1", "16", "256"] if a.quick else (["--long"] if a.long else []),
        ),
        ("bench_grad", ["--counts", "1", "5"] if a.quick else []),
    ]
    if (HERE / "bench_fit.py").exists():
        plan.append(
            (
                "bench_fit",
                ["--n", "16", "--no-loop"]
                if a.quick
                else ["--n", "64", "--devices", str(os.cpu_count() or 1)],
            )
        )
    plan.append(("profile_step", ["--repeats", "3"]))
    out = HERE / "results"
    out.mkdir(exist_ok=True)
    env = dict(os.environ)
    failed = []
    for name, args in plan:
        print(f"\n===== {name} {' '.join(args)}", flush=True)
        t0 = time.perf_counter()
        with open(out / f"{name}.txt", "w") as log:
            p = subprocess.Popen(
                [sys.executable, str(HERE / f"{name}.py"), *args],
                cwd=HERE,
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
            for line in p.stdout:
                if "Warning" in line and "jax" in line.lower():
                    continue
                sys.stdout.write(line)
                log.write(line)
            rc = p.wait()
        print(f"===== {name}: exit {rc} after {time.perf_counter() - t0:.0f} s", flush=True)
        if rc != 0:
            failed.append(name)
    if failed:
        print(f"failed: {', '.join(failed)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
