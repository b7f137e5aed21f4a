"""Atomic file output: write to a temporary file in the target folder, then rename.

A reader never sees a half-written file, and a failure leaves any previous file intact.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

from fmu_controller.errors import InputError


def _check_target(path: Path) -> None:
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise InputError(f"{path}: folder {parent} does not exist")
    if not parent.is_dir():
        raise InputError(f"{path}: {parent} is not a folder")
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not a file")
    if not os.access(parent, os.W_OK):
        raise InputError(f"{path}: folder {parent} is not writable")


def ensure_writable(path: str | os.PathLike) -> Path:
    """Fail early (InputError) if ``path`` cannot be written, before any long computation."""
    p = Path(path)
    _check_target(p)
    return p


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> Path:
    p = ensure_writable(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent if str(p.parent) else ".")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return p


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    return write_bytes_atomic(path, text.encode("utf-8"))
