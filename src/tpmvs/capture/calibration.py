"""Camera calibration of the rig: intrinsics by Zhang's method, then the stereo
extrinsics thermal↔visible with the intrinsics held fixed (OpenCV).

Stereo convention: ``x_thermal = R_s @ x_visible + t_s`` (metres).
Distortion: OpenCV's ``(k1, k2, p1, p2, k3)``; k3 is fixed to 0 by default, since
a few board images of a 320×256 sensor cannot pin it down.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from tpmvs.capture.boards import BoardSpec, detect_board
from tpmvs.errors import SceneError

MIN_INTRINSIC_IMAGES = 3


@dataclass
class CameraCalibration:
    """Intrinsics of one camera.

    Attributes:
        K: ``(3, 3)`` pixels. dist: ``(5,)`` OpenCV distortion coefficients.
        width, height: image size in pixels the calibration holds for.
        rms_px: overall reprojection RMS in pixels.
        per_image_rms_px: file name -> RMS of that image (pixels).
        rejected: names of the images where the board was not found.
    """

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int
    rms_px: float
    per_image_rms_px: dict[str, float] = field(default_factory=dict)
    rejected: list[str] = field(default_factory=list)


@dataclass
class StereoCalibration:
    """Rigid transform visible -> thermal: ``x_thermal = R_s x_visible + t_s``.

    Attributes:
        R_s: ``(3, 3)``. t_s: ``(3,)`` metres.
        rms_px: stereo reprojection RMS (both cameras), pixels.
        per_pair_rms_px: pair name -> (visible, thermal) RMS.
        rejected: pairs where either camera missed the board.
    """

    R_s: np.ndarray
    t_s: np.ndarray
    rms_px: float
    per_pair_rms_px: dict[str, list[float]] = field(default_factory=dict)
    rejected: list[str] = field(default_factory=list)


def _check_sizes(images: list[tuple[str, np.ndarray]]) -> tuple[int, int]:
    name0, img0 = images[0]
    for name, img in images[1:]:
        if img.shape != img0.shape:
            raise SceneError(
                Path(name),
                f"size {img.shape[::-1]} differs from {Path(name0).name}'s "
                f"{img0.shape[::-1]} (W, H)",
            )
    return img0.shape[1], img0.shape[0]


def detect_all(
    images: list[tuple[str, np.ndarray]], boards: list[BoardSpec]
) -> tuple[list[str], list[np.ndarray], list[np.ndarray], list[str]]:
    """Detect ``boards[k]`` in image k; returns the names where it was found, their
    object points ``(P, 3)`` and image points ``(P, 2)``, and the other names."""
    found, objs, points, rejected = [], [], [], []
    todo = zip(images, boards, strict=True)
    for (name, img), board in tqdm(todo, "finding boards", len(images), leave=False, disable=None):
        pts = detect_board(img, board)
        if pts is None:
            rejected.append(name)
        else:
            found.append(name)
            objs.append(board.object_points())
            points.append(pts)
    return found, objs, points, rejected


def calibrate_intrinsics(
    images: list[tuple[str, np.ndarray]],
    board: BoardSpec | list[BoardSpec],
    fix_k3: bool = True,
    min_images: int = MIN_INTRINSIC_IMAGES,
) -> CameraCalibration:
    """Zhang calibration from board images of one camera.

    Args:
        images: ``(file name, (H, W) grey image)`` pairs, all of one size.
        board: the target seen in them, or one per image (a camera's stereo
            pairs show another board than its own calibration images).
        fix_k3: hold the sixth-order radial term at zero.
        min_images: fewest images with a detected board to go on with.

    Returns:
        The intrinsics; images without a board are listed in ``rejected`` (and a
        warning names them), not fatal.

    Raises:
        SceneError: on mixed image sizes, or when fewer than ``min_images``
            images show the board (naming the ones that did not).
    """
    if not images:
        raise SceneError(Path("calibration"), "no calibration images")
    width, height = _check_sizes(images)
    boards = board if isinstance(board, list) else [board] * len(images)
    found, objs, points, rejected = detect_all(images, boards)
    if rejected:
        warnings.warn(
            f"board not found in {len(rejected)} image(s): {', '.join(rejected)}", stacklevel=2
        )
    if len(found) < min_images:
        folder = Path(images[0][0]).parent
        raise SceneError(
            folder,
            f"board ({boards[0].kind} {boards[0].rows}x{boards[0].cols}) found in {len(found)} "
            f"image(s), need "
            f"{min_images}; not found in: {', '.join(rejected) or '-'}",
        )
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    rms, K, dist, _, _, _, _, per_view = cv2.calibrateCameraExtended(
        objs, points, (width, height), None, None, flags=flags
    )
    return CameraCalibration(
        K=np.asarray(K, np.float64),
        dist=np.asarray(dist, np.float64).ravel()[:5],
        width=width,
        height=height,
        rms_px=float(rms),
        per_image_rms_px={n: float(e) for n, e in zip(found, np.ravel(per_view), strict=True)},
        rejected=rejected,
    )


def calibrate_stereo(
    pairs: list[tuple[str, np.ndarray, np.ndarray]],
    board: BoardSpec,
    visible: CameraCalibration,
    thermal: CameraCalibration,
) -> StereoCalibration:
    """Extrinsics visible -> thermal from simultaneous board images, intrinsics fixed.

    Args:
        pairs: ``(pair name, visible image, thermal image)``.
        board: the target both cameras see (the heated circle grid).
        visible, thermal: intrinsics from :func:`calibrate_intrinsics`.

    Raises:
        SceneError: when no pair shows the board in both images (naming them all).
    """
    names, pv, pt, rejected = [], [], [], []
    for name, vis, th in pairs:
        a, b = detect_board(vis, board), detect_board(th, board)
        if a is None or b is None:
            rejected.append(name)
        else:
            names.append(name)
            pv.append(a)
            pt.append(b)
    if rejected:
        warnings.warn(
            f"board not found in both images of pair(s): {', '.join(rejected)}", stacklevel=2
        )
    if not names:
        raise SceneError(
            Path("calibration/stereo"),
            f"board found in no stereo pair; tried {', '.join(rejected)}",
        )
    obj = board.object_points()
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-9)
    out = cv2.stereoCalibrateExtended(
        [obj] * len(names), pv, pt,
        visible.K.copy(), visible.dist.copy(), thermal.K.copy(), thermal.dist.copy(),
        (visible.width, visible.height), np.eye(3), np.zeros((3, 1)),
        flags=cv2.CALIB_FIX_INTRINSIC, criteria=criteria,
    )  # fmt: skip
    rms, R, T, per_view = out[0], out[5], out[6], out[-1]
    return StereoCalibration(
        R_s=np.asarray(R, np.float64),
        t_s=np.asarray(T, np.float64).ravel(),
        rms_px=float(rms),
        per_pair_rms_px={
            n: [float(x) for x in e] for n, e in zip(names, np.asarray(per_view), strict=True)
        },
        rejected=rejected,
    )
