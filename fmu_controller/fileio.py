"""Atomic file output: write to a temporary file in the target folder, then rename.

A reader never sees a half-written file, and a failure leaves any previous file intact.
Every way a target can be unwritable (missing or read-only folder, a folder such as /proc
that refuses new files, a full disk) is an :class:`InputError` naming the path, so the CLI
reports it as bad input (exit 2) with one line instead of a traceback.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

from fmu_controller.errors import InputError


def _parent(path: Path) -> Path:
    return path.parent if str(path.parent) else Path(".")


def _check_target(path: Path) -> None:
    parent = _parent(path)
    if not parent.exists():
        raise InputError(f"{path}: folder {parent} does not exist")
    if not parent.is_dir():
        raise InputError(f"{path}: {parent} is not a folder")
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not a file")
    if not os.access(parent, os.W_OK):
        raise InputError(f"{path}: folder {parent} is not writable")


def _cannot_write(path: Path, exc: OSError) -> InputError:
    return InputError(f"{path}: cannot write ({exc.strerror or exc})")


def _temp_file(p: Path, suffix: str) -> tuple[int, str]:
    """A new temporary file next to ``p`` (InputError naming ``p`` if the folder refuses it)."""
    try:
        return tempfile.mkstemp(prefix=f".{p.name}.", suffix=suffix, dir=_parent(p))
    except OSError as exc:
        raise _cannot_write(p, exc) from None


def ensure_writable(path: str | os.PathLike) -> Path:
    """Fail early (InputError) if ``path`` cannot be written, before any long computation.

    Besides the permission checks, a temporary file is created and removed next to the
    target: some folders pass ``os.access`` but refuse new files (``/proc``, read-only mounts).
    """
    p = Path(path)
    _check_target(p)
    fd, probe = _temp_file(p, ".probe")
    os.close(fd)
    os.unlink(probe)
    return p


def ensure_folder(path: str | os.PathLike) -> Path:
    """Create the output folder ``path`` if needed and check that files can be written in it."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(f"{p}: output folder exists and is not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{p}: cannot create the output folder ({exc.strerror or exc})") from None
    ensure_writable(p / ".write_test")
    return p


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> Path:
    p = Path(path)
    _check_target(p)
    fd, tmp = _temp_file(p, ".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError):
            raise _cannot_write(p, exc) from None
        raise
    return p


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    return write_bytes_atomic(path, text.encode("utf-8"))
