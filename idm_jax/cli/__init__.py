"""The ``idm`` command line: one subcommand per module in this package.

Each command module defines ``add_parser(subparsers)`` (returning its parser, with
``set_defaults(run=...)``). Known errors become a one-line reason and exit status 2,
never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from pathlib import Path

# (subcommand module, in the order they appear in `idm --help`)
COMMANDS = [
    "_simulate",
    "_reproduce",
    "_identify",
    "_optimize",
    "_diagnose",
    "_sweep",
]


class CLIError(Exception):
    """A user error the CLI reports in one line."""


def _enable_compile_cache() -> None:
    # The second `idm simulate` of the day should not compile again.
    import jax

    d = os.environ.get("IDM_JAX_CACHE_DIR", str(Path.home() / ".cache" / "idm_jax" / "jax"))
    if d.lower() in ("", "0", "off", "none"):
        return
    try:
        Path(d).mkdir(parents=True, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", d)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.1)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    except Exception:  # a read-only home: run without the cache
        return
    # JAX never caches an executable that holds a host callback, and equinox's runtime
    # checks (eqx.error_if, e.g. diffrax's "ts must be increasing") are host callbacks
    # in their default "raise" mode. The CLI checks every result itself (SimulationError
    # on a failed solve or a NaN state), so it switches those checks to "nan" mode (no
    # callback): then the simulate executables are cached. EQX_ON_ERROR, if set, wins.
    if "EQX_ON_ERROR" not in os.environ:
        try:
            import equinox._errors as _eqx_errors

            _eqx_errors.EQX_ON_ERROR = "nan"
        except (ImportError, AttributeError):  # another equinox: the cache just misses
            pass


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="idm",
        description="Simulate, identify and design the piezoelectric impact drive mechanism.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"idm_jax.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"idm_jax.cli.{name}":
                continue  # command not built yet
            raise
        mod.add_parser(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _enable_compile_cache()
    from .._params import ParameterError
    from .._simulate import SimulationError
    from ..io import DataError

    try:
        return int(args.run(args) or 0)
    except (CLIError, ParameterError, SimulationError, DataError, FileExistsError,
            FileNotFoundError, ValueError) as exc:
        print(f"idm {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"idm {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
