"""Atomic file writes: everything is written to a temporary name in the same directory and renamed."""

from __future__ import annotations

import io
import json
import os
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from actgen.errors import UserError

NPZ_READ_ERRORS = (OSError, KeyError, ValueError, TypeError, EOFError, zipfile.BadZipFile)
"""What numpy raises for a damaged .npz file (empty, truncated, not a zip, an array missing)."""

def damaged_file(kind: str, path: str | os.PathLike, error: Exception, fix: str) -> str:
    """The one-line message of a UserError for a file that cannot be read: which, what is wrong, what to do."""
    return f"damaged {kind} {path}: {error or type(error).__name__} ({fix})"


_UMASK = os.umask(0o022)
os.umask(_UMASK)
FILE_MODE = 0o666 & ~_UMASK
"""The mode of the files written here: what `open` would give them (0644 under the usual umask);
the temporary file they are written to starts as 0600."""


def ensure_writable_dir(path: str | os.PathLike) -> Path:
    """Create `path` if needed and check that files can be written there; a UserError otherwise."""
    directory = Path(path)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=directory, prefix=".write-check-"):
            pass
    except OSError as error:
        raise UserError(f"cannot write to directory {directory}: {error.strerror or error}") from None
    return directory


def atomic_write(path: str | os.PathLike, write: Callable[[BinaryIO], None]) -> Path:
    """Call `write` on a temporary file beside `path`, flush it to disk, then rename it to `path`."""
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        handle, temporary = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    except OSError as error:
        raise UserError(f"cannot write {target}: {error.strerror or error}") from None
    try:
        os.fchmod(handle, FILE_MODE)
        with os.fdopen(handle, "wb") as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, target)
    except OSError as error:
        _remove_quietly(temporary)
        raise UserError(f"cannot write {target}: {error.strerror or error}") from None
    except BaseException:
        _remove_quietly(temporary)
        raise
    return target


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    return atomic_write(path, lambda stream: stream.write(data))


def atomic_write_json(path: str | os.PathLike, value: Any) -> Path:
    text = json.dumps(value, indent=2, sort_keys=False) + "\n"
    return atomic_write_bytes(path, text.encode())


def atomic_save_npz(path: str | os.PathLike, **arrays: np.ndarray) -> Path:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return atomic_write_bytes(path, buffer.getvalue())


def atomic_save_npy(path: str | os.PathLike, array: np.ndarray) -> Path:
    return atomic_write(path, lambda stream: np.save(stream, array, allow_pickle=False))


def _remove_quietly(path: str) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass
