"""Turntable poses from an ArUco grid board lying on the turntable.

The rig is fixed and the object turns with the board, so the board frame is the
object frame and view i's board-to-camera pose is ``T_i = T_0 ∘ Rot(a, p, θ_i)``:
one rotation about a fixed axis (direction ``a`` through ``p``, board-0
coordinates) composed with the first pose. Poses from PnP start a joint
least-squares refinement of ``T_0``, ``a``, ``p`` and every ``θ_i`` on the marker
corners' reprojection error.

The world frame written to the scene: origin where the axis meets the board plane,
+z along the axis towards the cameras (SPEC: turntable up is +z), +x the board's x
made perpendicular to the axis. Board coordinates (OpenCV ``GridBoard``): first
marker's top-left corner at 0, x along a row, y down the columns, metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from tpmvs.errors import InputError, SceneError


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_pos(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and x > 0


@dataclass(frozen=True)
class MarkerBoard:
    """An ArUco grid board (``capture.json`` ``"markers"``)."""

    dictionary: str = "DICT_4X4_50"
    markers_x: int = 4
    markers_y: int = 3
    marker_length_m: float = 0.03
    marker_separation_m: float = 0.01
    first_id: int = 0

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> MarkerBoard:
        """Build from the ``markers`` entry of ``capture.json`` (missing keys: defaults).

        Raises:
            InputError: if the entry is missing or names no OpenCV dictionary.
        """
        if d is None:
            raise InputError(
                "markers", "capture.json needs a 'markers' entry when poses are 'aruco'"
            )
        if not isinstance(d, dict):
            raise InputError("markers", f"must be an object, got {d!r}")
        b = cls(**{k: d[k] for k in cls.__dataclass_fields__ if k in d})
        if not isinstance(b.dictionary, str) or not hasattr(cv2.aruco, b.dictionary):
            raise InputError(
                "markers.dictionary", f"{b.dictionary!r} is not an OpenCV ArUco dictionary"
            )
        rules = {
            "markers_x": (_is_int(b.markers_x) and b.markers_x >= 1, "an integer >= 1"),
            "markers_y": (_is_int(b.markers_y) and b.markers_y >= 1, "an integer >= 1"),
            "first_id": (_is_int(b.first_id) and b.first_id >= 0, "an integer >= 0"),
            "marker_length_m": (_is_pos(b.marker_length_m), "a length > 0 in metres"),
            "marker_separation_m": (_is_pos(b.marker_separation_m), "a length > 0 in metres"),
        }
        for key, (ok, rule) in rules.items():
            if not ok:
                raise InputError(f"markers.{key}", f"must be {rule}, got {getattr(b, key)!r}")
        dic = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, b.dictionary))
        n_ids = len(dic.bytesList)
        if b.first_id + b.markers_x * b.markers_y > n_ids:
            raise InputError(
                "markers",
                f"{b.markers_x}x{b.markers_y} markers from id {b.first_id} need more ids "
                f"than {b.dictionary} has ({n_ids})",
            )
        return b

    def cv_board(self) -> cv2.aruco.GridBoard:
        """The OpenCV board (ids ``first_id`` .. row by row)."""
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        n = self.markers_x * self.markers_y
        ids = np.arange(self.first_id, self.first_id + n, dtype=np.int32)
        size = (self.markers_x, self.markers_y)
        return cv2.aruco.GridBoard(size, self.marker_length_m, self.marker_separation_m, d, ids)

    @property
    def size_m(self) -> tuple[float, float]:
        """Board extent (x, y) in metres."""
        s, g = self.marker_length_m, self.marker_separation_m
        return (
            self.markers_x * s + (self.markers_x - 1) * g,
            self.markers_y * s + (self.markers_y - 1) * g,
        )


def detect_markers(gray: np.ndarray, board: MarkerBoard) -> tuple[np.ndarray, np.ndarray] | None:
    """Marker corners of ``board`` in a uint8 ``(H, W)`` image.

    Returns:
        ``(object points (P, 3), image points (P, 2))`` float64, or None when no
        marker of the board is found.
    """
    cvb = board.cv_board()
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.ArucoDetector(cvb.getDictionary(), params)
    corners, ids, _ = detector.detectMarkers(gray)
    if ids is None or len(ids) == 0:
        return None
    obj, img = cvb.matchImagePoints(corners, ids)
    if obj is None or len(obj) < 4:
        return None
    return obj.reshape(-1, 3).astype(np.float64), img.reshape(-1, 2).astype(np.float64)


@dataclass
class TurntableResult:
    """Refined poses of one camera over all views.

    Attributes:
        R, t: ``(N, 3, 3)``, ``(N, 3)`` world-to-camera in the turntable world frame.
        board_R, board_t: ``(N, 3, 3)``, ``(N, 3)`` board-to-camera poses.
        world_to_board: ``(4, 4)`` ``x_board = M @ x_world``.
        axis_board: ``(3,)`` unit rotation axis in board coordinates.
        angles_deg: ``(N,)`` turntable angle of each view (view 0 is 0).
        rms_px: refined reprojection RMS; pnp_rms_px: before refinement.
        per_view_rms_px: file name -> refined RMS.
    """

    R: np.ndarray
    t: np.ndarray
    board_R: np.ndarray
    board_t: np.ndarray
    world_to_board: np.ndarray
    axis_board: np.ndarray
    angles_deg: np.ndarray
    rms_px: float
    pnp_rms_px: float
    per_view_rms_px: dict[str, float] = field(default_factory=dict)


def _perp_basis(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    h = np.array([1.0, 0, 0]) if abs(a[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(a, h)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def _poses(x: np.ndarray, a0: np.ndarray, p0: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Unpack the parameter vector into board-to-camera ``R (n,3,3)``, ``t (n,3)``."""
    e1, e2 = _perp_basis(a0)
    R0 = Rotation.from_rotvec(x[0:3]).as_matrix()
    t0 = x[3:6]
    a = a0 + x[6] * e1 + x[7] * e2
    a /= np.linalg.norm(a)
    p = p0 + x[8] * e1 + x[9] * e2
    theta = np.concatenate([[0.0], x[10:]])
    Ra = Rotation.from_rotvec(theta[:, None] * a).as_matrix()
    R = R0 @ Ra
    t = (R0 @ (p - Ra @ p)[..., None])[..., 0] + t0
    return R, t


def _project(
    obj: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray, dist: np.ndarray
) -> np.ndarray:
    uv, _ = cv2.projectPoints(obj, cv2.Rodrigues(R)[0], t, K, dist)
    return uv.reshape(-1, 2)


def _pnp(
    obj: np.ndarray, img: np.ndarray, K: np.ndarray, dist: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist)
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
    return cv2.Rodrigues(rvec)[0], tvec.ravel()


def _initial_axis(R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Axis, point and angles from the relative motions ``T_0⁻¹ T_i``."""
    Rrel = R[0].T @ R
    trel = (R[0].T @ (t - t[0])[..., None])[..., 0]
    rv = Rotation.from_matrix(Rrel).as_rotvec()
    ref = rv[np.argmax(np.linalg.norm(rv, axis=1))]
    signs = np.where(rv @ ref < 0, -1.0, 1.0)
    a = (rv * signs[:, None]).sum(0)
    a /= np.linalg.norm(a)
    A = np.concatenate(list(np.eye(3) - Rrel[1:]))
    p = np.linalg.lstsq(A, np.concatenate(list(trel[1:])), rcond=None)[0]
    return a, p, rv @ a


def _world_frame(a: np.ndarray, p: np.ndarray, cam0_center: np.ndarray) -> np.ndarray:
    s = -p[2] / a[2] if abs(a[2]) > 1e-6 else 0.0
    o = p + s * a
    z = a if a @ (cam0_center - o) > 0 else -a
    x = np.array([1.0, 0, 0]) - z[0] * z
    x /= np.linalg.norm(x)
    M = np.eye(4)
    M[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    M[:3, 3] = o
    return M


def estimate_turntable(
    images: list[tuple[str, np.ndarray]], board: MarkerBoard, K: np.ndarray, dist: np.ndarray
) -> TurntableResult:
    """Poses of a fixed camera over turntable views from ArUco markers.

    Args:
        images: ``(file name, uint8 (H, W) image)`` per view, in view order.
        board: the marker board on the turntable.
        K, dist: the camera's intrinsics and OpenCV distortion.

    Raises:
        SceneError: when the dictionary matches nothing in any image (naming every
            file tried), or a single view shows no marker (naming it).
    """
    found = [(name, detect_markers(img, board)) for name, img in images]
    missing = [name for name, d in found if d is None]
    if len(missing) == len(found):
        raise SceneError(
            Path(images[0][0]).parent.parent,
            f"no {board.dictionary} marker (ids {board.first_id}..) found in any of: "
            f"{', '.join(missing)}",
        )
    if missing:
        raise SceneError(
            Path(missing[0]), f"no {board.dictionary} marker found; cannot pose this view"
        )
    dets = [d for _, d in found]
    pnp = [_pnp(o, i, K, dist) for o, i in dets]
    R = np.stack([r for r, _ in pnp])
    t = np.stack([tt for _, tt in pnp])
    n = len(dets)

    def residual(x: np.ndarray) -> np.ndarray:
        Rx, tx = _poses(x, a0, p0, n)
        return np.concatenate(
            [(_project(o, Rx[k], tx[k], K, dist) - i).ravel() for k, (o, i) in enumerate(dets)]
        )

    pnp_res = np.concatenate(
        [(_project(o, R[k], t[k], K, dist) - i).ravel() for k, (o, i) in enumerate(dets)]
    )
    turned = np.rad2deg(Rotation.from_matrix(R[0].T @ R).magnitude()).max()
    if n >= 2 and turned < 1.0:
        raise SceneError(
            Path(images[1][0]), f"the turntable turned only {turned:.2f} deg over all views"
        )
    if n >= 2:
        a0, p0, theta = _initial_axis(R, t)
        x0 = np.concatenate([Rotation.from_matrix(R[0]).as_rotvec(), t[0], [0, 0, 0, 0], theta[1:]])
        # Huber: a marker decoded with a wrong id must not drag the axis along
        sol = least_squares(residual, x0, x_scale="jac", loss="huber", f_scale=2.0)
        R, t = _poses(sol.x, a0, p0, n)
        e1, e2 = _perp_basis(a0)
        a = a0 + sol.x[6] * e1 + sol.x[7] * e2
        a /= np.linalg.norm(a)
        p = p0 + sol.x[8] * e1 + sol.x[9] * e2
        angles = np.concatenate([[0.0], np.rad2deg(sol.x[10:])])
    else:  # one view: no axis to fit; take the board normal through its first corner
        a, p, angles = np.array([0.0, 0, 1]), np.zeros(3), np.zeros(1)
    M = _world_frame(a, p, -R[0].T @ t[0])
    per_view = {}
    sq = []
    for k, (name, (o, i)) in enumerate(zip([nm for nm, _ in found], dets, strict=True)):
        r = _project(o, R[k], t[k], K, dist) - i
        per_view[name] = float(np.sqrt((r**2).sum(1).mean()))
        sq.append((r**2).sum(1))
    Rw = R @ M[:3, :3]
    tw = (R @ M[:3, 3][:, None])[..., 0] + t
    if a @ M[:3, 2] < 0:
        angles = -angles
    angles = np.mod(angles, 360.0)
    return TurntableResult(
        R=Rw,
        t=tw,
        board_R=R,
        board_t=t,
        world_to_board=M,
        axis_board=M[:3, 2].copy(),
        angles_deg=angles,
        rms_px=float(np.sqrt(np.concatenate(sq).mean())),
        pnp_rms_px=float(np.sqrt((pnp_res.reshape(-1, 2) ** 2).sum(1).mean())),
        per_view_rms_px=per_view,
    )


def compose_stereo(
    R: np.ndarray, t: np.ndarray, R_s: np.ndarray, t_s: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World-to-thermal poses from world-to-visible ``R (N,3,3)``, ``t (N,3)`` and the
    stereo extrinsics ``x_thermal = R_s x_visible + t_s``."""
    return R_s @ R, (R_s @ t[..., None])[..., 0] + t_s
