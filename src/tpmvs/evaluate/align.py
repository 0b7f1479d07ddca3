"""Rigid (optionally similarity) alignment of a reconstruction onto the ground
truth by ICP (Besl & McKay 1992), as the paper does before computing metrics.

Correspondences come from a k-d tree over dense ground-truth surface samples,
moved onto the sample's tangent plane; each iteration solves the best rigid
motion in closed form (Kabsch/Umeyama for point-to-point) or by a linearised
least-squares step (point-to-plane).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from tpmvs.errors import InputError
from tpmvs.evaluate.distances import sample_surface

ALIGN_KINDS = ("icp", "none")


@dataclass(frozen=True)
class Alignment:
    """``x_aligned = scale * R @ x + t``, applied to the predicted mesh.

    Attributes:
        kind: ``"icp"`` or ``"none"``.
        R: ``(3, 3)`` rotation.
        t: ``(3,)`` translation, scene units.
        scale: isotropic scale (1 unless ICP ran with ``with_scale``).
        rmse: RMS correspondence distance at the end (inlier pairs), or None.
        iterations: ICP iterations run.
    """

    kind: str = "none"
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))
    scale: float = 1.0
    rmse: float | None = None
    iterations: int = 0

    @property
    def matrix(self) -> np.ndarray:
        """``(4, 4)`` homogeneous transform."""
        T = np.eye(4)
        T[:3, :3] = self.scale * self.R
        T[:3, 3] = self.t
        return T

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Transform points ``(..., 3)``."""
        return self.scale * np.asarray(x) @ self.R.T + self.t

    def apply_mesh(self, mesh: trimesh.Trimesh) -> trimesh.Trimesh:
        """A transformed copy of ``mesh``."""
        out = mesh.copy()
        out.apply_transform(self.matrix)
        return out

    @property
    def angle_deg(self) -> float:
        """Rotation angle of ``R`` in degrees."""
        return float(np.rad2deg(Rotation.from_matrix(self.R).magnitude()))

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "R": self.R.tolist(),
            "t": self.t.tolist(),
            "scale": float(self.scale),
            "rotation_deg": self.angle_deg,
            "rmse": self.rmse,
            "iterations": self.iterations,
        }


def _umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool) -> tuple[np.ndarray, ...]:
    """Least-squares ``s, R, t`` with ``dst ≈ s R src + t``."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / a.var(0).sum()) if with_scale else 1.0
    return s, R, mu_d - s * R @ mu_s


def _point_to_plane(src: np.ndarray, dst: np.ndarray, nrm: np.ndarray) -> tuple[np.ndarray, ...]:
    """One linearised step minimising ``Σ ((R src + t - dst) · n)²``."""
    A = np.concatenate([np.cross(src, nrm), nrm], axis=1)
    b = ((dst - src) * nrm).sum(1)
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    return 1.0, Rotation.from_rotvec(x[:3]).as_matrix(), x[3:]


def icp_align(
    source: trimesh.Trimesh,
    target: trimesh.Trimesh,
    n_points: int = 20_000,
    max_iterations: int = 100,
    tolerance: float = 1e-7,
    method: str = "point_to_plane",
    with_scale: bool = False,
    trim: float = 3.0,
    seed: int = 0,
) -> Alignment:
    """Align ``source`` (the reconstruction) onto ``target`` (the ground truth).

    Args:
        source: mesh to move, scene units.
        target: fixed mesh, scene units.
        n_points: samples on the source; the target gets 4× as many.
        max_iterations: iteration cap.
        tolerance: stop when the RMS distance improves by less than this
            fraction of the target's bounding-box diagonal.
        method: ``"point_to_plane"`` (default: converges in a few iterations) or
            ``"point_to_point"`` (Besl & McKay; slow to slide along smooth,
            near-symmetric surfaces).
        with_scale: also fit an isotropic scale (point-to-point only).
        trim: pairs farther than ``trim`` × the median pair distance are
            ignored, so that floaters and missing parts do not drag the fit.
        seed: sampling seed.

    Returns:
        The :class:`Alignment` that maps ``source`` onto ``target``.
    """
    if method not in ("point_to_point", "point_to_plane"):
        raise InputError("method", f"must be 'point_to_point' or 'point_to_plane', got {method!r}")
    if with_scale and method != "point_to_point":
        raise InputError("with_scale", "is supported with method='point_to_point' only")
    if max_iterations < 1 or not trim > 0:
        raise InputError("max_iterations/trim", "must be positive")
    src0, _ = sample_surface(source, n_points, seed)
    dst_pts, dst_face = sample_surface(target, 4 * n_points, seed + 1)
    dst_nrm = target.face_normals[dst_face]
    tree = cKDTree(dst_pts)
    diag = float(np.linalg.norm(target.bounds[1] - target.bounds[0]))
    s, R, t = 1.0, np.eye(3), np.zeros(3)
    prev, rmse, it = np.inf, np.inf, 0
    for it in range(1, max_iterations + 1):  # noqa: B007 (the count is reported)
        cur = s * src0 @ R.T + t
        _, j = tree.query(cur)
        # Project onto the nearest sample's tangent plane: a closest point on the
        # surface, not on the sampling, else ICP sticks at the sample spacing.
        nrm = dst_nrm[j]
        off = ((cur - dst_pts[j]) * nrm).sum(1)
        match = cur - off[:, None] * nrm
        d = np.abs(off)
        keep = d <= trim * max(np.median(d), 1e-12)
        rmse = float(np.sqrt(np.mean(d[keep] ** 2)))
        if prev - rmse < tolerance * diag:
            break
        prev = rmse
        if method == "point_to_point":
            ds, dR, dt = _umeyama(cur[keep], match[keep], with_scale)
        else:
            ds, dR, dt = _point_to_plane(cur[keep], match[keep], nrm[keep])
        s, R, t = ds * s, dR @ R, ds * dR @ t + dt
    return Alignment("icp", R, t, s, rmse, it)


def align_meshes(
    pred: trimesh.Trimesh, gt: trimesh.Trimesh, kind: str = "icp", **icp_kwargs: Any
) -> Alignment:
    """The alignment of ``kind`` (``"icp"`` or ``"none"``) of ``pred`` onto ``gt``."""
    if kind == "none":
        return Alignment()
    if kind == "icp":
        return icp_align(pred, gt, **icp_kwargs)
    raise InputError("align", f"must be one of {ALIGN_KINDS}, got {kind!r}")
