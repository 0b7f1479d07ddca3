"""A ``scale_mat`` for data that come without one: the bounding sphere of the
visual hull carved from the masks (used for MVAS folders and other imports).
"""

from __future__ import annotations

import numpy as np

from tpmvs.errors import InputError
from tpmvs.geometry import Camera, bounding_sphere_scale_mat, project


def optical_axes_center(cameras: list[Camera]) -> np.ndarray:
    """``(3,)`` the point nearest (least squares) to every camera's optical axis.

    Falls back to the mean camera centre when the axes are all parallel.
    """
    A, b = np.zeros((3, 3)), np.zeros(3)
    for c in cameras:
        P = np.eye(3) - np.outer(c.R[2], c.R[2])  # projector orthogonal to the axis
        A += P
        b += P @ c.center
    if np.linalg.matrix_rank(A) < 3:
        return np.mean([c.center for c in cameras], axis=0)
    return np.linalg.solve(A, b)


def visual_hull_scale_mat(
    cameras: list[Camera], masks: np.ndarray, resolution: int = 64, margin: float = 1.1
) -> np.ndarray:
    """``(4, 4)`` ``scale_mat`` (``x_world = scale_mat @ x_norm``) whose unit sphere
    holds the visual hull of ``masks``.

    Voxels of a ``resolution``³ grid, in the ball in front of every camera around
    :func:`optical_axes_center`, are kept where at least half of the views see
    them and every view that sees them has them inside its mask.

    Args:
        cameras: N calibrated views.
        masks: ``(N, H, W)`` bool object masks.
        resolution: voxels along each axis of the carving grid.
        margin: radius factor over the hull's bounding sphere (plus one voxel).

    Raises:
        InputError: if no voxel survives carving (masks and cameras disagree).
    """
    masks = np.asarray(masks, dtype=bool)
    if masks.ndim != 3 or len(masks) != len(cameras):
        raise InputError("masks", f"expected ({len(cameras)}, H, W), got {masks.shape}")
    c0 = optical_axes_center(cameras)
    r0 = 0.95 * min(np.linalg.norm(c.center - c0) for c in cameras)
    g = np.linspace(-r0, r0, resolution)
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    x = x[np.linalg.norm(x, axis=1) <= r0] + c0
    keep = np.ones(len(x), bool)
    n_seen = np.zeros(len(x), np.int64)
    for c, m in zip(cameras, masks):
        uv, depth = project(x, c.K, c.R, c.t)
        u, v = np.rint(uv[:, 0]).astype(np.int64), np.rint(uv[:, 1]).astype(np.int64)
        seen = (depth > 0) & (u >= 0) & (u < m.shape[1]) & (v >= 0) & (v < m.shape[0])
        inside = np.zeros(len(x), bool)
        inside[seen] = m[v[seen], u[seen]]
        keep &= (inside | ~seen) & (depth > 0)
        n_seen += seen
    # a voxel few views see is unconstrained, not part of the object
    keep &= n_seen >= max(1, (len(cameras) + 1) // 2)
    if not keep.any():
        raise InputError("masks", "carve away every voxel: masks and cameras disagree")
    S = bounding_sphere_scale_mat(x[keep], margin=margin)
    S[:3, :3] += np.eye(3) * (g[1] - g[0])
    return S
