"""Pinhole cameras in the OpenCV convention (SPEC §1).

* camera frame: x right, y down, z forward (into the scene);
* extrinsics world-to-camera: ``x_cam = R @ x_world + t``; centre ``-Rᵀ t``;
* pixels ``(u, v)`` = (column, row), the centre of pixel (u, v) sits at (u, v);
  the ray through it has direction ``Rᵀ K⁻¹ [u, v, 1]ᵀ``;
* ``world_mat = [K [R | t]; 0 0 0 1]`` (IDR/NeuS ``cameras.npz``).

Functions take NumPy arrays or torch tensors, broadcast over leading axes and
return the kind they were given.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from tpmvs.errors import InputError
from tpmvs.geometry import _backend as B


@dataclass(frozen=True)
class Camera:
    """One calibrated pinhole view (float64 NumPy).

    Attributes:
        K: ``(3, 3)`` intrinsics in pixels.
        R: ``(3, 3)`` world-to-camera rotation.
        t: ``(3,)`` world-to-camera translation.
        width: image width in pixels (number of columns).
        height: image height in pixels (number of rows).
    """

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int

    @property
    def center(self) -> np.ndarray:
        """``(3,)`` camera centre in world coordinates, ``-Rᵀ t``."""
        return camera_center(self.R, self.t)

    @property
    def world_mat(self) -> np.ndarray:
        """``(4, 4)`` ``[K [R|t]; 0 0 0 1]`` as stored in ``cameras.npz``."""
        return compose_world_mat(self.K, self.R, self.t)

    @classmethod
    def from_world_mat(cls, world_mat: np.ndarray, width: int, height: int) -> Camera:
        K, R, t = decompose_world_mat(world_mat)
        return cls(K=K, R=R, t=t, width=int(width), height=int(height))


def compose_world_mat(K: Any, R: Any, t: Any) -> np.ndarray:
    """``(4, 4)`` projection ``[K [R|t]; 0 0 0 1]`` from intrinsics and extrinsics."""
    K, R, t = (np.asarray(a, dtype=np.float64) for a in (K, R, t))
    P = np.eye(4)
    P[:3, :3] = K @ R
    P[:3, 3] = K @ t.reshape(3)
    return P


def decompose_world_mat(world_mat: Any, name: str = "world_mat") -> tuple[np.ndarray, ...]:
    """Split ``[K [R|t]]`` into ``K`` (upper triangular, positive diagonal, K[2,2]=1),
    a proper rotation ``R`` and ``t``.

    Raises:
        InputError: if the matrix is not finite, not (3,4)/(4,4), or its left
            3×3 block is singular, so that no camera produces it.
    """
    from scipy.linalg import rq

    P = np.asarray(world_mat, dtype=np.float64)
    if P.shape not in ((3, 4), (4, 4)):
        raise InputError(name, f"expected a (4, 4) or (3, 4) matrix, got shape {P.shape}")
    if not np.all(np.isfinite(P)):
        raise InputError(name, "contains NaN or infinite entries")
    P = P[:3, :4]
    M = P[:, :3]
    # |det M| < 1e-12 · max(1, max|M|)³, with M scaled first: huge entries do not overflow
    if abs(np.linalg.det(M / max(1.0, np.abs(M).max()))) < 1e-12:
        raise InputError(name, "its left 3x3 block is singular: not a camera projection")
    K, R = rq(M)
    signs = np.diag(np.sign(np.diag(K)))
    K, R = K @ signs, signs @ R
    if np.linalg.det(R) < 0:  # P is defined up to scale; a negative scale flips R
        K, R, P = -K, -R, -P
    t = np.linalg.solve(K, P[:, 3])
    scale = K[2, 2]
    K = K / scale
    if np.any(np.diag(K) <= 0):
        raise InputError(name, "does not decompose into intrinsics with positive focal lengths")
    return K, R, t


def camera_center(R: Any, t: Any) -> Any:
    """Camera centre ``-Rᵀ t``; ``R`` ``(..., 3, 3)``, ``t`` ``(..., 3)`` -> ``(..., 3)``."""
    return -(B.mT(R) @ t[..., None])[..., 0]


def to_camera(x: Any, R: Any, t: Any) -> Any:
    """World points ``(..., 3)`` to the camera frame: ``R x + t``."""
    return (R @ x[..., None])[..., 0] + t


def project(x: Any, K: Any, R: Any, t: Any) -> tuple[Any, Any]:
    """Project world points ``(..., 3)``.

    Returns:
        ``uv`` ``(..., 2)`` pixel coordinates (column, row) and ``depth`` ``(...,)``
        (camera-frame z; positive in front of the camera).
    """
    xc = to_camera(x, R, t)
    depth = xc[..., 2]
    h = (K @ xc[..., None])[..., 0]
    uv = h[..., :2] / h[..., 2:3]
    return uv, depth


def pixel_grid(width: int, height: int) -> np.ndarray:
    """``(H, W, 2)`` float64 array of pixel coordinates ``(u, v)`` = (column, row)."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    return np.stack([u, v], axis=-1)


def pixel_rays(uv: Any, K: Any, R: Any, t: Any) -> tuple[Any, Any]:
    """Rays through pixels ``uv`` ``(..., 2)``.

    Returns:
        ``origins`` ``(..., 3)`` (the camera centre) and unit ``directions``
        ``(..., 3)`` in world coordinates, ``∝ Rᵀ K⁻¹ [u, v, 1]ᵀ``. ``K``, ``R``
        and ``t`` broadcast against the leading axes of ``uv`` (for per-pixel
        cameras pass ``R[:, None]`` etc.).
    """
    h = B.cat([uv, B.ones_like(uv[..., :1])], axis=-1)
    d = (B.mT(R) @ (B.inv(K) @ h[..., None]))[..., 0]
    d = d / B.norm(d)
    return camera_center(R, t) + 0 * d, d


def look_at(eye: Any, target: Any, up: Any = (0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera ``R, t`` of a camera at ``eye`` looking at ``target``.

    The image's -v direction (up on screen) is the projection of ``up``.
    """
    eye, target, up = (np.asarray(a, dtype=np.float64).reshape(3) for a in (eye, target, up))
    z = target - eye
    if np.linalg.norm(z) == 0:
        raise InputError("eye", "equals target: the viewing direction is undefined")
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise InputError("up", "is parallel to the viewing direction")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # points down on screen
    R = np.stack([x, y, z])
    return R, -R @ eye


def turntable_cameras(
    n_views: int,
    distance: float,
    elevation_deg: float,
    K: Any,
    width: int,
    height: int,
    target: Any = (0.0, 0.0, 0.0),
    up: Any = (0.0, 0.0, 1.0),
    start_deg: float = 0.0,
) -> list[Camera]:
    """Cameras of a turntable capture: ``n_views`` evenly spaced azimuths around
    ``up`` through ``target``, at ``distance`` and ``elevation_deg`` above the
    horizontal plane, each looking at ``target``.
    """
    if n_views < 1:
        raise InputError("n_views", f"must be at least 1, got {n_views}")
    if not distance > 0:
        raise InputError("distance", f"must be positive, got {distance}")
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    target = np.asarray(target, dtype=np.float64)
    a = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(up, a)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    el = np.deg2rad(elevation_deg)
    cams = []
    for i in range(n_views):
        az = np.deg2rad(start_deg) + 2 * np.pi * i / n_views
        d = np.cos(el) * (np.cos(az) * e1 + np.sin(az) * e2) + np.sin(el) * up
        R, t = look_at(target + distance * d, target, up)
        cams.append(Camera(K=np.asarray(K, dtype=np.float64), R=R, t=t, width=width, height=height))
    return cams
