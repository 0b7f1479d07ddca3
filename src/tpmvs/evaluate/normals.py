"""Normal maps of a mesh seen by the scene's cameras, and angular errors.

A mesh is ray-cast through every pixel centre (embree through trimesh when
available); the normal at the first hit is the barycentric blend of the vertex
normals (``smooth=True``) or the face normal. The first hit of a closed surface
seen from outside always faces the camera, so normals are flipped to face it:
this makes the metric blind to a mesh's winding order, never to its shape.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh
from tqdm import tqdm

from tpmvs.errors import InputError
from tpmvs.geometry import Camera, pixel_grid, pixel_rays


def _intersector(mesh: trimesh.Trimesh) -> Any:
    try:
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        return RayMeshIntersector(mesh)
    except Exception:  # embreex missing (e.g. not x86-64): exact but slower fallback
        from trimesh.ray.ray_triangle import RayMeshIntersector

        return RayMeshIntersector(mesh)


def render_normal_map(
    mesh: trimesh.Trimesh, camera: Camera, smooth: bool = True, intersector: Any = None
) -> tuple[np.ndarray, np.ndarray]:
    """World-frame unit normals and depths of ``mesh`` at every pixel of ``camera``.

    Returns:
        ``normals`` ``(H, W, 3)`` float32 (NaN where no surface is hit) and
        ``depth`` ``(H, W)`` float32 distance along the ray (NaN off the mesh).
    """
    ray = intersector if intersector is not None else _intersector(mesh)
    H, W = camera.height, camera.width
    uv = pixel_grid(W, H).reshape(-1, 2)
    o, d = pixel_rays(uv, camera.K, camera.R, camera.t)
    o = np.broadcast_to(o, d.shape)
    normals = np.full((H * W, 3), np.nan, np.float32)
    depth = np.full(H * W, np.nan, np.float32)
    loc, ri, fi = ray.intersects_location(o, d, multiple_hits=False)
    if len(ri):
        if smooth:
            bary = trimesh.triangles.points_to_barycentric(mesh.triangles[fi], loc)
            n = (mesh.vertex_normals[mesh.faces[fi]] * bary[..., None]).sum(1)
        else:
            n = mesh.face_normals[fi].copy()
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        n *= np.where((n * d[ri]).sum(1, keepdims=True) > 0, -1.0, 1.0)
        normals[ri] = n
        depth[ri] = np.linalg.norm(loc - o[ri], axis=1)
    return normals.reshape(H, W, 3), depth.reshape(H, W)


def render_normal_maps(
    mesh: trimesh.Trimesh, cameras: list[Camera], smooth: bool = True, progress: bool = False
) -> np.ndarray:
    """``(N, H, W, 3)`` float32 world-frame normal maps of ``mesh`` in each camera
    (NaN off the mesh); see :func:`render_normal_map`."""
    if not cameras:
        raise InputError("cameras", "must hold at least one camera")
    ray = _intersector(mesh)
    views = tqdm(cameras, desc="normal maps", disable=not progress, leave=False)
    return np.stack([render_normal_map(mesh, c, smooth, ray)[0] for c in views])


@dataclass(frozen=True)
class NormalErrorResult:
    """Angular error between predicted and ground-truth normal maps.

    Attributes:
        mae_deg: mean angular error over all compared pixels of all views, degrees.
        median_deg: median angular error, degrees.
        coverage: compared pixels / ground-truth pixels (the prediction misses
            the rest).
        n_pixels: number of compared pixels.
        per_view_mae_deg: ``(N,)`` mean error of each view (NaN if none compared).
        error_deg: ``(N, H, W)`` float32 error maps, NaN where not compared.
    """

    mae_deg: float
    median_deg: float
    coverage: float
    n_pixels: int
    per_view_mae_deg: np.ndarray
    error_deg: np.ndarray


def angular_error_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle in degrees between unit vectors ``a`` and ``b`` ``(..., 3)``
    (``atan2(|a×b|, a·b)``, accurate at small angles)."""
    return np.rad2deg(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), (a * b).sum(-1)))


def normal_error(pred_normals: np.ndarray, gt_normals: np.ndarray) -> NormalErrorResult:
    """Compare normal maps on the pixels where both are finite.

    Args:
        pred_normals: ``(N, H, W, 3)`` unit normals, NaN where the prediction has
            no surface.
        gt_normals: ``(N, H, W, 3)`` unit normals, NaN off the object (the
            ``gt/thermal_normals`` stack).
    """
    pred, gt = np.asarray(pred_normals, np.float64), np.asarray(gt_normals, np.float64)
    if pred.shape != gt.shape or pred.ndim != 4 or pred.shape[-1] != 3:
        raise InputError(
            "pred_normals", f"shape {pred.shape} must equal gt_normals {gt.shape} = (N, H, W, 3)"
        )
    gt_ok = np.isfinite(gt).all(-1)
    both = gt_ok & np.isfinite(pred).all(-1)
    err = np.full(gt.shape[:-1], np.nan, np.float32)
    err[both] = angular_error_deg(pred[both], gt[both])
    n_gt = int(gt_ok.sum())
    if n_gt == 0:
        raise InputError("gt_normals", "has no finite normal on any pixel")
    vals = err[both]
    with np.errstate(invalid="ignore"):
        counts = both.sum((1, 2))
        per_view = np.where(counts > 0, np.nansum(err, (1, 2)) / np.maximum(counts, 1), np.nan)
    mae = float(vals.mean()) if vals.size else float("nan")
    med = float(np.median(vals)) if vals.size else float("nan")
    return NormalErrorResult(mae, med, vals.size / n_gt, int(vals.size), per_view, err)
