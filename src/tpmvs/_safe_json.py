"""Reading JSON files that come from users: bounded size and nesting, clear errors.

Every JSON file tpmvs reads from a folder someone else may have made
(``scene.json``, ``capture.json``, ``calibration.json``, ``--config`` files,
MVAS ``params.json``, a run folder's ``metrics.json``) goes through
:func:`read_json`. It refuses, before parsing, a file larger than
:data:`MAX_BYTES` or nested deeper than :data:`MAX_DEPTH` (a 100 MB file of
``[[[[...`` would otherwise exhaust memory or the parser's recursion), and turns
every decoding fault into a :class:`~tpmvs.errors.SceneError` naming the file.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from tpmvs.errors import SceneError

MAX_BYTES = 32 * 1024 * 1024
"""Largest JSON file read (32 MiB; the largest tpmvs writes are a few hundred kB)."""
MAX_DEPTH = 64
"""Deepest nesting of arrays and objects accepted (tpmvs files nest 4 deep)."""

_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)


def nesting_depth(data: bytes) -> int:
    """Deepest ``[``/``{`` nesting of JSON text ``data`` (brackets inside strings
    are not counted). Linear time, no recursion."""
    code = np.frombuffer(_STRING.sub(b'""', data), dtype=np.uint8)
    step = np.zeros(code.shape, np.int64)
    step[(code == ord("[")) | (code == ord("{"))] = 1
    step[(code == ord("]")) | (code == ord("}"))] = -1
    return int(np.cumsum(step).max(initial=0))


def loads_limited(data: bytes | str, where: str | os.PathLike, max_depth: int = MAX_DEPTH) -> Any:
    """``json.loads`` with the nesting limit; faults raise :class:`SceneError` at ``where``."""
    raw = data.encode("utf-8", "surrogatepass") if isinstance(data, str) else data
    depth = nesting_depth(raw)
    if depth > max_depth:
        raise SceneError(where, f"JSON nested {depth} deep, more than the limit of {max_depth}")
    try:
        return json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise SceneError(where, f"is not UTF-8 text (byte {e.start})") from e
    except (ValueError, RecursionError) as e:
        raise SceneError(where, f"is not valid JSON ({e})") from e


def read_json(
    path: str | os.PathLike,
    expect: type | None = dict,
    max_bytes: int = MAX_BYTES,
    max_depth: int = MAX_DEPTH,
) -> Any:
    """Parse the JSON file ``path`` within the limits.

    Args:
        path: the file.
        expect: the type the top-level value must have (``dict``: a JSON object;
            None: anything).
        max_bytes: refuse larger files (before reading them).
        max_depth: refuse deeper nesting (before parsing).

    Returns:
        The parsed value.

    Raises:
        SceneError: naming ``path`` if it is missing, unreadable, too large, too
            deep, not UTF-8, not JSON, or not of type ``expect``.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        if not path.is_file():
            raise SceneError(path, "is not a file")
        if size > max_bytes:
            raise SceneError(
                path,
                f"is {size / 2**20:.1f} MiB, more than the {max_bytes / 2**20:.0f} MiB "
                "allowed for a JSON file",
            )
        data = path.read_bytes()
    except FileNotFoundError as e:
        raise SceneError(path, "is missing") from e
    except OSError as e:
        raise SceneError(path, f"cannot be read ({e.strerror or e})") from e
    value = loads_limited(data, path, max_depth)
    if expect is not None and not isinstance(value, expect):
        want = {dict: "a JSON object", list: "a JSON array"}.get(expect, expect.__name__)
        raise SceneError(path, f"must hold {want}, got {type(value).__name__}")
    return value


__all__ = ["MAX_BYTES", "MAX_DEPTH", "loads_limited", "nesting_depth", "read_json"]
