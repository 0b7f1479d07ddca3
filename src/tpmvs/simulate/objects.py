"""Objects to simulate: built-in meshes made in code, and mesh files brought to the table.

Every mesh leaves this module z-up, watertight and smooth enough for
vertex-interpolated normals. A per-face part id (``mesh.face_attributes["part"]``)
tells the simulator which refractive index each face has; only the tumbler has
more than one part (body 0, lid 1).

Built-ins are surfaces of revolution of a closed profile ``(r(s), z(s))`` that
starts and ends on the axis, so that both poles close with a single vertex and
no sharp rim breaks the smooth normals.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import trimesh

from tpmvs.data.meshes import read_mesh
from tpmvs.errors import InputError

STRESS_SHAPES = ("spindle", "finned", "cup", "grooved", "relief")
"""Procedural stress shapes (:mod:`tpmvs.simulate.stress`): thin parts, creases, relief."""

BUILTINS = ("sphere", "vase", "bottle", "tumbler", *STRESS_SHAPES)


def part_ids(mesh: trimesh.Trimesh) -> np.ndarray:
    """``(F,)`` int part id per face (all zeros when the mesh has none)."""
    part = mesh.face_attributes.get("part") if hasattr(mesh, "face_attributes") else None
    if part is None or len(part) != len(mesh.faces):
        return np.zeros(len(mesh.faces), dtype=np.int64)
    return np.asarray(part, dtype=np.int64)


def _with_part(mesh: trimesh.Trimesh, part: int) -> trimesh.Trimesh:
    mesh.face_attributes["part"] = np.full(len(mesh.faces), part, dtype=np.int64)
    return mesh


def revolve(
    profile: np.ndarray,
    n_theta: int = 256,
    relief: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> trimesh.Trimesh:
    """Closed surface of revolution about the z axis.

    Args:
        profile: ``(M, 2)`` points ``(r, z)`` from the bottom pole to the top pole;
            the first and last must have ``r = 0``, the others ``r > 0``.
        n_theta: vertices per ring.
        relief: optional ``f(theta (M-2, n_theta), z (M-2, n_theta)) -> factor`` that
            multiplies the radius of the ring vertices (a pattern on the surface).

    Returns:
        A watertight mesh with outward-facing triangles.
    """
    profile = np.asarray(profile, dtype=np.float64)
    r, z = profile[1:-1, 0], profile[1:-1, 1]
    if profile[0, 0] != 0 or profile[-1, 0] != 0 or np.any(r <= 0):
        raise InputError("profile", "must start and end on the axis (r = 0) with r > 0 between")
    theta = np.linspace(0.0, 2 * np.pi, n_theta, endpoint=False)
    th, zz = np.meshgrid(theta, z)
    rr = np.broadcast_to(r[:, None], th.shape) * (1.0 if relief is None else relief(th, zz))
    ring = np.stack([rr * np.cos(th), rr * np.sin(th), zz], axis=-1).reshape(-1, 3)
    verts = np.concatenate([[[0, 0, profile[0, 1]]], ring, [[0, 0, profile[-1, 1]]]])
    n_rings, top = len(r), len(verts) - 1
    idx = 1 + np.arange(n_rings * n_theta).reshape(n_rings, n_theta)
    nxt = np.roll(idx, -1, axis=1)
    faces = [np.stack([np.zeros(n_theta, int), nxt[0], idx[0]], 1)]  # bottom fan, facing -z
    a, b, c, d = idx[:-1], nxt[:-1], idx[1:], nxt[1:]
    faces += [np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)]
    faces.append(np.stack([idx[-1], nxt[-1], np.full(n_theta, top)], 1))
    mesh = trimesh.Trimesh(verts, np.concatenate(faces), process=False)
    return _with_part(mesh, 0)


def _rounded_profile(
    radius: Callable[[np.ndarray], np.ndarray],
    h: float,
    fillet: float,
    n: int = 240,
    top_dip: float = 0.0,
) -> np.ndarray:
    """Profile of a solid with a side ``r = radius(z)`` for z in [0, h], flat-ish bottom and
    top discs joined to the side by quarter-circle fillets of radius ``fillet``.
    ``top_dip`` > 0 sinks the centre of the top disc (a concave dish)."""
    q = np.linspace(0, np.pi / 2, 16)[1:-1]
    zs = np.linspace(fillet, h - fillet, n)
    r0, r1 = radius(np.array([fillet]))[0], radius(np.array([h - fillet]))[0]
    disc = np.linspace(0, 1, 12)[:-1]
    bottom = np.stack([disc * (r0 - fillet), np.zeros_like(disc)], 1)
    fb = np.stack([r0 - fillet + fillet * np.sin(q), fillet - fillet * np.cos(q)], 1)
    side = np.stack([radius(zs), zs], 1)
    ft = np.stack([r1 - fillet + fillet * np.cos(q), h - fillet + fillet * np.sin(q)], 1)
    rt = disc[::-1] * (r1 - fillet)
    top = np.stack([rt, h - top_dip * (1 - (rt / max(r1 - fillet, 1e-9)) ** 2) ** 2], 1)
    return np.concatenate([bottom, fb, side, ft, top])


def _sphere() -> trimesh.Trimesh:
    return _with_part(trimesh.creation.icosphere(subdivisions=5, radius=0.5), 0)


def _vase() -> trimesh.Trimesh:
    def radius(z):
        body = 0.16 + 0.2 * np.exp(-(((z - 0.32) / 0.2) ** 2))  # belly
        waist = -0.09 * np.exp(-(((z - 0.68) / 0.1) ** 2))  # concave waist
        lip = 0.1 * np.exp(-(((z - 0.97) / 0.08) ** 2))  # flared lip
        grooves = -0.015 * sum(np.exp(-(((z - zg) / 0.02) ** 2)) for zg in (0.13, 0.52, 0.83))
        return body + waist + lip + grooves

    def relief(th, z):  # vertical flutes on the belly
        return 1.0 + 0.035 * np.sin(12 * th) * np.exp(-(((z - 0.32) / 0.13) ** 2))

    return revolve(_rounded_profile(radius, 1.0, 0.03, n=480, top_dip=0.08), 256, relief)


def _bottle() -> trimesh.Trimesh:
    def radius(z):
        shoulder = 0.5 * (1 + np.tanh((z - 0.7) / 0.05))  # 0 on the body, 1 on the neck
        r = 0.24 * (1 - shoulder) + 0.055 * shoulder
        return r + 0.015 * np.exp(-(((z - 1.12) / 0.025) ** 2))  # bead under the lip

    return revolve(_rounded_profile(radius, 1.2, 0.025, n=400), 192)


def _tumbler() -> trimesh.Trimesh:
    body = revolve(_rounded_profile(lambda z: 0.25 + 0.05 * z / 0.8, 0.8, 0.02), 192)
    lid = revolve(_rounded_profile(lambda z: 0.31 + 0.0 * z, 0.14, 0.04), 192)
    lid.apply_translation([0.0, 0.0, 0.8])
    mesh = trimesh.util.concatenate([body, _with_part(lid, 1)])
    mesh.face_attributes["part"] = np.concatenate([part_ids(body), np.ones(len(lid.faces), int)])
    return mesh


_MAKERS = {"sphere": _sphere, "vase": _vase, "bottle": _bottle, "tumbler": _tumbler}


def builtin_mesh(name: str) -> trimesh.Trimesh:
    """A built-in object, z-up, about one unit tall, standing on or around z = 0.

    Args:
        name: ``"sphere"``, ``"vase"`` (relief flutes, grooves, concave waist and top),
            ``"bottle"`` (thin neck), ``"tumbler"`` (body part 0 and lid part 1), or a
            stress shape of :mod:`tpmvs.simulate.stress` (``STRESS_SHAPES``).

    Raises:
        InputError: for an unknown name.
    """
    if name in STRESS_SHAPES:
        from tpmvs.simulate.stress import MAKERS

        return MAKERS[name]()
    if name not in _MAKERS:
        raise InputError("name", f"unknown built-in object {name!r}; choose from {BUILTINS}")
    return _MAKERS[name]()


DEFAULT_PX_PER_DIAG = 2 * 1250.0 * np.sin(np.arctan(0.5 * 0.7 * 256 / 1250.0))
"""Pixels across an object's bounding-box diagonal at ``tpmvs simulate``'s default
camera (about 179; :data:`tpmvs.simulate.stress.PX_PER_DIAG`)."""


def load_object(
    mesh_or_builtin: str | Path | trimesh.Trimesh,
    size_m: float = 0.15,
    up: str = "y",
    max_edge_px: float | None = 2.0,
) -> trimesh.Trimesh:
    """The object placed on the table: z-up, bounding box centred on the z axis with its
    bottom at z = 0, scaled so that the bounding-box diagonal is ``size_m`` metres.

    A coarse mesh is made smooth first. The simulator shades with vertex-interpolated
    normals, so a mesh whose facets span several pixels would give AoLP images of a
    smooth object and silhouettes and ground truth of a faceted one: the two disagree
    by the facets' sagitta (0.1-0.2 % of the diagonal on ``fuze_bottle.obj``, 1000
    faces, about 7 px per edge). Such a mesh (median edge above ``max_edge_px`` at
    the default camera) gets Loop subdivision until it is below: geometry, normals and
    ground truth then describe one smooth surface.

    Args:
        mesh_or_builtin: a built-in name (see :func:`builtin_mesh`), a path to an
            OBJ/PLY/STL/OFF/glTF file, or a mesh (taken as z-up).
        size_m: bounding-box diagonal after scaling, metres.
        up: the up axis of a mesh *file* (``"y"``, the usual OBJ convention, or ``"z"``);
            built-ins and meshes passed in are already z-up.
        max_edge_px: median edge length, in pixels of the default camera, above which
            the mesh is subdivided (None: never; at most 4 rounds, 4 million faces).

    Returns:
        A new mesh (the input is not modified) with ``face_attributes["part"]``.

    Raises:
        InputError: bad ``size_m``/``up`` or unknown name; SceneError: a missing,
            empty or unreadable mesh file.
    """
    if not (np.isfinite(size_m) and size_m > 0):
        raise InputError("size_m", f"must be a positive length in metres, got {size_m}")
    if up not in ("y", "z"):
        raise InputError("up", f"must be 'y' or 'z', got {up!r}")
    if isinstance(mesh_or_builtin, trimesh.Trimesh):
        mesh = mesh_or_builtin.copy()
    elif isinstance(mesh_or_builtin, str) and mesh_or_builtin in BUILTINS:
        mesh = builtin_mesh(mesh_or_builtin)
    else:
        path = Path(mesh_or_builtin)
        if not path.suffix and not path.exists():
            raise InputError(
                "mesh_or_builtin",
                f"{str(mesh_or_builtin)!r} is neither a built-in ({', '.join(BUILTINS)}) "
                "nor a mesh file",
            )
        mesh = read_mesh(path)
        if up == "y":  # y-up to z-up: (x, y, z) -> (x, -z, y), a proper rotation
            mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    if max_edge_px is not None:
        mesh = smooth_coarse_mesh(mesh, max_edge_px)
    parts = part_ids(mesh)
    lo, hi = mesh.bounds
    diag = float(np.linalg.norm(hi - lo))
    if diag <= 0:
        raise InputError("mesh_or_builtin", "the mesh has zero extent")
    mesh.apply_translation([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    mesh.apply_scale(size_m / diag)
    mesh.face_attributes["part"] = parts
    return mesh


def smooth_coarse_mesh(mesh: trimesh.Trimesh, max_edge_px: float) -> trimesh.Trimesh:
    """``mesh`` Loop-subdivided until its median edge is at most ``max_edge_px`` pixels
    of the default camera (:func:`load_object`); a fine mesh is returned as it is.

    Vertices that differ only in texture coordinates or normals are merged first (a
    mesh split along its UV seams would open up). A mesh of several parts, or one
    that is not watertight once merged, is left alone: subdivision would mix the parts
    or pull open boundaries inwards.
    """
    if not np.isfinite(max_edge_px) or max_edge_px <= 0:
        raise InputError("max_edge_px", f"must be a positive number, got {max_edge_px}")
    if len(mesh.faces) == 0:
        return mesh
    diag = float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))
    limit = max_edge_px * diag / DEFAULT_PX_PER_DIAG
    if diag <= 0 or np.median(mesh.edges_unique_length) <= limit:
        return mesh
    merged = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
    merged.merge_vertices(merge_tex=True, merge_norm=True)
    if not merged.is_watertight or len(np.unique(part_ids(mesh))) > 1:
        return mesh
    v, f = merged.vertices, merged.faces
    for _ in range(4):
        if len(f) * 4 > 4_000_000:
            break
        v, f = trimesh.remesh.subdivide_loop(v, f, iterations=1)
        edges = np.linalg.norm(v[f[:, [1, 2, 0]]] - v[f], axis=-1)
        if np.median(edges) <= limit:
            break
    out = trimesh.Trimesh(v, f, process=True)
    out.metadata["subdivided_from"] = {
        "faces": len(mesh.faces),
        "median_edge_px": float(np.median(mesh.edges_unique_length) * DEFAULT_PX_PER_DIAG / diag),
    }
    return out
