"""File access of :mod:`idm_jax.io`: reading a text file, and the rule that a writer
never overwrites an existing file unless told to, nor ever an input file."""

from __future__ import annotations

from pathlib import Path

from ._io_base import DataError


def _read_text(path: Path) -> str:
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            return fh.read()
    except UnicodeDecodeError as exc:
        raise DataError(
            f"{path}: not a UTF-8 text file (byte {exc.start}): save it as UTF-8 CSV text"
        ) from None
    except OSError as exc:
        raise DataError(f"{path}: cannot be read ({exc.strerror or exc})") from None


def _check_writable(path: Path, overwrite: bool, protect=()):
    rp = path.resolve()
    for q in protect:
        if Path(q).resolve() == rp:
            raise DataError(f"{path}: refusing to write over an input file; choose another path")
    if path.exists() and not overwrite:
        raise DataError(
            f"{path} exists: refusing to overwrite it; choose another path or delete it first"
        )
