"""Scene normalisation (IDR ``scale_mat``) and the angles of a normal seen by a camera."""

from __future__ import annotations

from typing import Any

import numpy as np

from tpmvs.errors import InputError
from tpmvs.geometry import _backend as B


def bounding_sphere_scale_mat(points: Any, margin: float = 1.1) -> np.ndarray:
    """``(4, 4)`` ``scale_mat`` with ``x_world = scale_mat @ x_normalized`` that maps
    the unit sphere onto a sphere holding every point of ``points`` ``(N, 3)``.

    The sphere is centred on the bounding-box centre, radius = ``margin`` × the
    largest distance from that centre.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(p) == 0 or not np.all(np.isfinite(p)):
        raise InputError("points", "must be a non-empty finite (N, 3) array")
    c = 0.5 * (p.min(0) + p.max(0))
    r = margin * np.linalg.norm(p - c, axis=1).max()
    if r <= 0:
        raise InputError("points", "all points coincide: no sphere to fit")
    S = np.eye(4)
    S[:3, :3] *= r
    S[:3, 3] = c
    return S


def normal_azimuth(n_cam: Any) -> Any:
    """Azimuth ``φ = atan2(n_y, n_x) mod π`` of camera-frame normals ``(..., 3)``."""
    phi = B.atan2(n_cam[..., 1], n_cam[..., 0])
    return phi % np.pi


def zenith_angle(n_world: Any, points: Any, center: Any) -> Any:
    """Angle between unit normals and the direction from the surface points to the
    camera centre ``center`` ``(3,)`` (radians, in [0, π])."""
    v = center - points
    v = v / B.norm(v)
    return B.arccos((n_world * v).sum(-1))
