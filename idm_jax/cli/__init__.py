"""The ``idm`` command line: one subcommand per module in this package.

Each command module defines ``add_parser(subparsers)`` (returning its parser, with
``set_defaults(run=...)``). Building the parser imports neither JAX nor the model: a
command imports what it needs inside its ``run`` function, so ``idm --help``, ``idm
--version`` and a bad flag answer at once.

Exit status: 0 on success; 2 for a usage error (a bad flag or argument, a bad input
file, an output path that exists or would overwrite an input: everything detected
before the work starts); 1 for a failure of the work itself (a solver or a fit that
fails); 130 on Ctrl-C. Known errors are reported in one line, never a traceback. A
command marks the start of its work with :func:`idm_jax.cli._common.start_work`; an
error it raises before that is a usage error, after it a failure. :class:`CLIError`
is always a usage error, :class:`CLIFailure` always a failure.
"""

from __future__ import annotations

import argparse
import importlib
import os
import shlex
import sys
from pathlib import Path

from .._errors import IDMError

# (subcommand module, in the order they appear in `idm --help`)
COMMANDS = [
    "_simulate",
    "_reproduce",
    "_identify",
    "_optimize",
    "_diagnose",
    "_sweep",
]

EXIT_USAGE = 2
EXIT_FAILURE = 1


class CLIError(IDMError):
    """A usage error the CLI reports in one line (exit status 2)."""


class CLIFailure(IDMError):
    """A failure of the command's work the CLI reports in one line (exit status 1)."""


def version() -> str:
    """The installed idm_jax's version (the package metadata, else ``idm_jax.__version__``)."""
    from importlib.metadata import PackageNotFoundError, version as _meta_version

    try:
        return _meta_version("idm_jax")
    except PackageNotFoundError:  # a source tree on sys.path
        import idm_jax

        return str(idm_jax.__version__)


def command_line(argv=None) -> str:
    """The command line as a shell would read it (recorded in the reports)."""
    args = sys.argv[1:] if argv is None else list(argv)
    return shlex.join(["idm", *map(str, args)])


def _enable_compile_cache() -> None:
    """The second `idm simulate` of the day should not compile again.

    Configured through JAX's and equinox's environment variables when they are not
    imported yet (the usual case: the commands import them lazily), else through
    ``jax.config``. JAX's own variables (``JAX_COMPILATION_CACHE_DIR``,
    ``JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS``, ...) set by the user win.
    """
    d = os.environ.get("IDM_JAX_CACHE_DIR", str(Path.home() / ".cache" / "idm_jax" / "jax"))
    if d.lower() in ("", "0", "off", "none"):
        return
    try:
        Path(d).mkdir(parents=True, exist_ok=True)
    except OSError:  # a read-only home: run without the cache
        return
    settings = {
        "jax_compilation_cache_dir": d,
        "jax_persistent_cache_min_compile_time_secs": "0.1",
        "jax_persistent_cache_min_entry_size_bytes": "0",
    }
    settings = {k: v for k, v in settings.items() if k.upper() not in os.environ}  # user's win
    if "jax" in sys.modules:
        import jax

        for k, v in settings.items():
            jax.config.update(k, v if k.endswith("_dir") else float(v) if "." in v else int(v))
    else:
        os.environ.update({k.upper(): v for k, v in settings.items()})
    # JAX never caches an executable that holds a host callback, and equinox's runtime
    # checks (eqx.error_if, e.g. diffrax's "ts must be increasing") are host callbacks
    # in their default "raise" mode. The CLI checks every result itself (SimulationError
    # on a failed solve or a NaN state), so it switches those checks to "nan" mode (no
    # callback) with equinox's documented EQX_ON_ERROR variable: then the simulate
    # executables are cached. A value set by the user wins; once equinox is imported
    # (idm_jax.cli.main called from Python) the setting is left alone.
    if "equinox" not in sys.modules:
        os.environ.setdefault("EQX_ON_ERROR", "nan")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="idm",
        description="Simulate, identify and design the piezoelectric impact drive mechanism.",
        epilog="Run `idm COMMAND --help` for a command's options. Exit status: 0 success, "
        "2 usage error, 1 failure.",
    )
    parser.add_argument("--version", action="version", version=f"idm (idm_jax) {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"idm_jax.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"idm_jax.cli.{name}":
                continue  # command not built yet
            raise
        mod.add_parser(sub)
    return parser


def _usage_errors() -> tuple[type[BaseException], ...]:
    # the standard bases of the library's errors (ParameterError, DataError, ... are
    # ValueErrors), plus missing or clashing files
    return (IDMError, ValueError, OSError)


def _failures() -> tuple[type[BaseException], ...]:
    # a failed solve is never a usage error, whenever it happens; the module is only
    # consulted when a command has imported it
    out: list[type[BaseException]] = [CLIFailure]
    mod = sys.modules.get("idm_jax._simulate")
    if mod is not None:
        out.append(mod.SimulationError)
    return tuple(out)


def main(argv=None) -> int:
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv:  # `idm` alone: the help, as `idm --help` prints it
        parser.print_help()
        return 0
    args = parser.parse_args(argv)
    if args.command is None:  # options but no command
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    args.command_line = command_line(argv)
    args.work_started = False
    _enable_compile_cache()
    try:
        return int(args.run(args) or 0)
    except KeyboardInterrupt:
        print(f"idm {args.command}: interrupted", file=sys.stderr)
        return 130
    except _failures() + _usage_errors() as exc:
        if isinstance(exc, CLIError):
            code = EXIT_USAGE
        elif isinstance(exc, _failures()) or args.work_started:
            code = EXIT_FAILURE
        else:
            code = EXIT_USAGE
        print(f"idm {args.command}: error: {exc}", file=sys.stderr)
        return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
