"""Atomic file output: every file tpmvs writes appears whole or not at all.

Each writer builds the file under a hidden temporary name in the destination's
folder and renames it into place with :func:`os.replace` (atomic on one file
system), so an interrupt, a full disk or a crash never leaves half a file, and
a previous file of the same name survives until the new one is complete.
Faults of the destination (a folder where a file should be, a folder that cannot
be made, no permission) raise :class:`~tpmvs.errors.SceneError` naming the path.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from tpmvs.errors import SceneError, WriteError

FILE_MODE = 0o644
"""Permissions of written files (``mkstemp`` alone would make them private, 0600)."""


def make_parent(path: str | os.PathLike) -> Path:
    """Create the folder that will hold ``path`` (and its parents).

    Raises:
        SceneError: naming the folder, and the file that is in the way if one is.
    """
    parent = Path(path).parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        blocking = next((p for p in (parent, *parent.parents) if p.exists()), None)
        if blocking is not None and not blocking.is_dir():
            raise SceneError(parent, f"cannot create the folder: {blocking} is a file") from e
        raise SceneError(parent, f"cannot create the folder ({e.strerror or e})") from e
    return parent


def _prepare(path: str | os.PathLike) -> Path:
    path = Path(path)
    if path.is_dir():
        raise SceneError(path, "is a folder; expected a file name to write")
    make_parent(path)
    return path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """A temporary path beside ``path`` that becomes ``path`` when the block succeeds.

    Write to the yielded path with any library (``np.savez``, ``fig.savefig``, ...);
    on a clean exit it replaces ``path``, on an exception it is deleted.

    Args:
        path: the destination file; its parent folders are created.
        suffix: suffix of the temporary name (default: ``path``'s own), for
            writers that pick the format from the name.

    Yields:
        The temporary path (an empty file already exists there).
    """
    path = _prepare(path)
    try:
        fd, name = tempfile.mkstemp(
            dir=path.parent,
            prefix=f".{path.name}.",
            suffix=path.suffix if suffix is None else suffix,
        )
    except OSError as e:
        raise WriteError(path, f"cannot be written ({e.strerror or e})") from e
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
    except WriteError:
        tmp.unlink(missing_ok=True)
        raise
    except OSError as e:  # a full disk, a file-size limit: the destination is untouched
        tmp.unlink(missing_ok=True)
        raise WriteError(path, f"cannot be written ({e.strerror or e})") from e
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    try:
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise WriteError(path, f"cannot be written ({e.strerror or e})") from e


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (flushed to disk before the rename).

    Returns:
        The written path.
    """
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    return Path(path)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically. Returns the path."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def to_jsonable(x: Any) -> Any:
    """``x`` with NumPy arrays and scalars, tuples and paths turned into JSON types.

    Non-finite floats become ``None`` (JSON has no NaN); dictionary keys become strings.
    """
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    if isinstance(x, os.PathLike):
        return os.fspath(x)
    return x


def atomic_write_json(path: str | os.PathLike, obj: Any, indent: int = 2) -> Path:
    """Write ``obj`` (through :func:`to_jsonable`) as indented JSON, atomically."""
    return atomic_write_text(path, json.dumps(to_jsonable(obj), indent=indent) + "\n")


def atomic_save_npy(path: str | os.PathLike, array: np.ndarray) -> Path:
    """``np.save`` ``array`` to ``path`` (a ``.npy`` file) atomically. Returns the path."""
    with atomic_path(path, suffix=".npy") as tmp:
        np.save(tmp, np.asarray(array))
    return Path(path)


def atomic_save_npz(path: str | os.PathLike, compressed: bool = True, **arrays: Any) -> Path:
    """``np.savez[_compressed]`` the named ``arrays`` to ``path`` atomically."""
    save = np.savez_compressed if compressed else np.savez
    with atomic_path(path, suffix=".npz") as tmp:
        save(tmp, **arrays)
    return Path(path)
