"""Ray casting against a triangle mesh: first hits, smooth normals, part ids.

Uses Embree through trimesh (``embreex``) when it is installed, and trimesh's
pure-Python intersector otherwise (with a warning: it is much slower).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import trimesh

from tpmvs.simulate.objects import part_ids


@dataclass
class Hits:
    """First intersections of a batch of rays.

    Attributes:
        hit: ``(R,)`` bool, the ray hits the mesh.
        points: ``(R, 3)`` hit points (NaN where ``hit`` is False).
        normals: ``(R, 3)`` unit smooth normals, barycentric interpolation of the
            vertex normals, never facing away from the ray origin (NaN off hits).
        part: ``(R,)`` part id of the hit face (-1 off hits).
        face_normals: ``(R, 3)`` geometric unit normals of the hit triangles (NaN off hits).
    """

    hit: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    part: np.ndarray
    face_normals: np.ndarray


class MeshCaster:
    """Casts rays against one mesh; build once, cast many batches.

    Args:
        mesh: a triangle mesh in world units.
    """

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        self.mesh = mesh
        self.parts = part_ids(mesh)
        self.vertex_normals = np.asarray(mesh.vertex_normals, dtype=np.float64)
        self.triangles = np.asarray(mesh.triangles, dtype=np.float64)
        try:
            from trimesh.ray.ray_pyembree import RayMeshIntersector

            self.intersector = RayMeshIntersector(mesh, scale_to_box=False)
            self.backend = "embree"
        except Exception:  # embreex missing or not loadable on this platform
            warnings.warn(
                "embreex is not available; ray casting falls back to trimesh's slow "
                "intersector (pip install embreex)",
                RuntimeWarning,
                stacklevel=2,
            )
            self.intersector = trimesh.ray.ray_triangle.RayMeshIntersector(mesh)
            self.backend = "triangle"

    def first_hit_ids(self, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(tri, ray, location)`` of the first hit of each ray that hits."""
        tri, ray, loc = self.intersector.intersects_id(
            origins, dirs, multiple_hits=False, return_locations=True
        )
        return np.asarray(tri, int), np.asarray(ray, int), np.asarray(loc, np.float64)

    def any_hit(self, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """``(R,)`` bool: each ray hits the mesh."""
        out = np.zeros(len(origins), dtype=bool)
        if len(origins):
            out[self.first_hit_ids(origins, dirs)[1]] = True
        return out

    def cast(self, origins: np.ndarray, dirs: np.ndarray) -> Hits:
        """First hits of rays ``origins`` ``(R, 3)`` along unit ``dirs`` ``(R, 3)``."""
        n = len(origins)
        hit = np.zeros(n, dtype=bool)
        points = np.full((n, 3), np.nan)
        normals = np.full((n, 3), np.nan)
        part = np.full(n, -1, dtype=np.int64)
        face_normals = np.full((n, 3), np.nan)
        tri, ray, loc = self.first_hit_ids(origins, dirs)
        if len(ray):
            bary = trimesh.triangles.points_to_barycentric(self.triangles[tri], loc)
            vn = self.vertex_normals[self.mesh.faces[tri]]  # (h, 3 vertices, 3)
            nrm = np.einsum("hk,hkc->hc", bary, vn)
            nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
            # near the silhouette an interpolated normal may lean slightly away from the
            # camera; tilt it back to grazing (θ just below 90°) rather than flip it
            cos = np.einsum("hc,hc->h", nrm, dirs[ray])
            back = cos > -1e-6
            nrm[back] -= (cos[back] + 1e-6)[:, None] * dirs[ray][back]
            nrm[back] /= np.linalg.norm(nrm[back], axis=1, keepdims=True)
            hit[ray], points[ray], normals[ray], part[ray] = True, loc, nrm, self.parts[tri]
            face_normals[ray] = self.mesh.face_normals[tri]
        return Hits(hit, points, normals, part, face_normals)
