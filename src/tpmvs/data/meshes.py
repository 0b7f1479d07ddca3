"""Reading mesh files (OBJ, PLY, STL, OFF, glTF) with one set of checks and messages.

Every part that opens a mesh (the simulator's objects, the scene reader's
``gt/mesh.ply``, the evaluation) should come through :func:`read_mesh`, so that a
broken file gives the same clear :class:`~tpmvs.errors.SceneError` everywhere.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import trimesh

from tpmvs.errors import SceneError

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")
"""File name suffixes :func:`read_mesh` accepts (case-insensitive)."""


def read_mesh(path: str | os.PathLike, process: bool = True) -> trimesh.Trimesh:
    """Load one triangle mesh, checked.

    Args:
        path: a mesh file, one of :data:`MESH_SUFFIXES`; a file holding several
            meshes (a glTF scene) is concatenated into one.
        process: let trimesh merge duplicate vertices and drop degenerate faces
            (False keeps the file's vertices and faces exactly, e.g. for evaluation).

    Returns:
        The mesh, in the file's own units and axes.

    Raises:
        SceneError: naming ``path`` if it is missing, not a mesh file, unreadable,
            without triangles or with non-finite vertex coordinates.
    """
    path = Path(path)
    if not path.is_file():
        raise SceneError(path, "mesh file not found")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise SceneError(path, f"not a mesh file (expected one of {', '.join(MESH_SUFFIXES)})")
    if path.suffix.lower() == ".stl":
        _check_stl(path)
    try:
        mesh = trimesh.load(path, force="mesh", process=process)
    except ModuleNotFoundError as e:  # trimesh's fallbacks for odd files need extras
        raise SceneError(path, f"cannot be read as a mesh (not a valid {path.suffix} file)") from e
    except Exception as e:  # trimesh raises many kinds for a broken file
        raise SceneError(path, f"cannot be read as a mesh ({type(e).__name__}: {e})") from e
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise SceneError(path, "holds no triangles")
    if not np.all(np.isfinite(mesh.vertices)):
        raise SceneError(path, "has non-finite vertex coordinates")
    return mesh


def _check_stl(path: Path) -> None:
    """A binary STL states its triangle count: the file must be 84 + 50·n bytes.

    trimesh's answer to a broken STL has changed between releases (an exception, or
    an empty mesh); this check gives the same message whatever the version.
    """
    with open(path, "rb") as f:
        head = f.read(84)
    if head[:5].lower() == b"solid":  # ASCII STL: trimesh's parser checks it
        return
    size = path.stat().st_size
    n = int.from_bytes(head[80:84], "little") if len(head) == 84 else -1
    if n < 0 or size != 84 + 50 * n:
        raise SceneError(
            path,
            f"cannot be read as a mesh (not a valid .stl file: {size} bytes, "
            f"a binary STL of {max(n, 0)} triangles has {84 + 50 * max(n, 0)})",
        )
