"""Calibration boards: their 3D points and their detection in an image.

Three kinds, as ``capture.json`` names them:

* ``"checkerboard"``: ``rows`` × ``cols`` *inner* corners, ``spacing_m`` the square side;
* ``"circles"``: a symmetric grid of ``rows`` × ``cols`` circles, ``spacing_m`` apart;
* ``"circles_asymmetric"``: OpenCV's asymmetric grid, ``cols`` circles per row and
  ``rows`` rows; neighbouring rows are offset by ``spacing_m`` and circles in one
  row are ``2 spacing_m`` apart (object point ``((2j + i mod 2) s, i s, 0)``).

Board coordinates: x along a row, y down the rows, z = 0 on the board, in metres.
A heated pegboard seen in the thermal band shows *hot* (bright) holes; OpenCV's
blob detector looks for dark blobs, so ``invert="auto"`` tries the image as it
is and then inverted. Where the heater leaves a hot spot (a background that varies
more than half the hole contrast), the search runs first on the image minus its
median background: the gradient would otherwise pull blob centres by ~0.5 px.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from tpmvs.errors import InputError

BOARD_KINDS = ("checkerboard", "circles", "circles_asymmetric")


@dataclass(frozen=True)
class BoardSpec:
    """A planar calibration target.

    Attributes:
        kind: one of ``BOARD_KINDS``.
        rows: rows of corners or circles.
        cols: corners or circles per row.
        spacing_m: square side (checkerboard) or grid pitch (circles), metres.
        invert: ``"auto"``, ``True`` or ``False``: invert the image before
            circle detection (bright circles on a dark background).
    """

    kind: str
    rows: int
    cols: int
    spacing_m: float
    invert: bool | str = "auto"

    @classmethod
    def from_dict(cls, d: dict[str, Any], name: str = "board") -> BoardSpec:
        """Build from a ``capture.json`` entry, naming ``name`` on bad values."""
        if not isinstance(d, dict):
            raise InputError(name, f"must be an object with kind/rows/cols/spacing_m, got {d!r}")
        kind = d.get("kind", d.get("type"))
        if kind not in BOARD_KINDS:
            raise InputError(f"{name}.kind", f"must be one of {BOARD_KINDS}, got {kind!r}")
        try:
            rows, cols, spacing = int(d["rows"]), int(d["cols"]), float(d["spacing_m"])
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(name, f"needs integer rows, cols and a number spacing_m ({e})") from e
        if rows < 2 or cols < 2 or not spacing > 0:
            raise InputError(name, f"rows, cols must be >= 2 and spacing_m > 0, got {d}")
        invert = d.get("invert", "auto")
        if invert not in ("auto", True, False):
            raise InputError(f"{name}.invert", f"must be 'auto', true or false, got {invert!r}")
        return cls(kind, rows, cols, spacing, invert)

    def to_dict(self) -> dict[str, Any]:
        """The ``capture.json`` entry of this board."""
        return {
            "kind": self.kind,
            "rows": self.rows,
            "cols": self.cols,
            "spacing_m": self.spacing_m,
            "invert": self.invert,
        }

    @property
    def pattern_size(self) -> tuple[int, int]:
        """OpenCV ``patternSize`` = (points per row, rows)."""
        return (self.cols, self.rows)

    def object_points(self) -> np.ndarray:
        """``(rows*cols, 3)`` float32 board points in metres, in OpenCV's detection order."""
        i, j = np.mgrid[0 : self.rows, 0 : self.cols]
        i, j = i.ravel().astype(np.float64), j.ravel().astype(np.float64)
        x = (2 * j + i % 2) if self.kind == "circles_asymmetric" else j
        pts = np.stack([x * self.spacing_m, i * self.spacing_m, 0 * x], axis=1)
        return pts.astype(np.float32)

    def circle_radius_m(self) -> float:
        """Radius the synthetic renderer draws circles with (a third of the nearest spacing)."""
        pitch = self.spacing_m * (np.sqrt(2) if self.kind == "circles_asymmetric" else 1.0)
        return pitch / 3.0


def to_uint8(image: np.ndarray) -> np.ndarray:
    """Stretch a grey image of any dtype to uint8 between its 0.5 and 99.5 percentiles.

    Thermal counts span a few hundred levels of a 14/16-bit range; detectors need
    the contrast spread over 0..255.
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim == 3:
        img = img.mean(axis=2)
    finite = img[np.isfinite(img)]
    if finite.size == 0:
        return np.zeros(img.shape, np.uint8)
    lo, hi = np.percentile(finite, [0.5, 99.5])
    scale = 255.0 / (hi - lo) if hi > lo else 0.0
    out = np.clip((np.nan_to_num(img, nan=lo) - lo) * scale, 0, 255)
    return out.round().astype(np.uint8)


def _background(image: np.ndarray) -> np.ndarray:
    """Smooth background of a board image: a median over windows of about a ninth
    of the image size (holes cover well under half of any such window)."""
    from scipy import ndimage

    img = np.asarray(image, dtype=np.float32)
    f = 80.0 / max(img.shape)  # the median runs on an ~80-pixel-wide copy: fast
    small = cv2.resize(img, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
    bg = ndimage.median_filter(small, size=9, mode="nearest")
    return cv2.resize(cv2.GaussianBlur(bg, (0, 0), 1.0), img.shape[::-1])


def _circle_candidates(image: np.ndarray) -> list[np.ndarray]:
    """uint8 images to search for circles in: the stretched image and the image
    minus its background, the latter first where the plate is unevenly heated
    (background range above half the hole contrast)."""
    img = np.asarray(image, dtype=np.float32)
    if img.ndim == 3:
        img = img.mean(axis=2)
    bg = _background(img)
    flat = img - bg
    lo, hi = np.percentile(flat, [1, 99])
    blo, bhi = np.percentile(bg, [1, 99])
    both = [to_uint8(img), to_uint8(flat)]
    return both[::-1] if (bhi - blo) > 0.5 * (hi - lo) else both


def _find_circles(gray: np.ndarray, board: BoardSpec) -> np.ndarray | None:
    flags = (
        cv2.CALIB_CB_ASYMMETRIC_GRID
        if board.kind == "circles_asymmetric"
        else cv2.CALIB_CB_SYMMETRIC_GRID
    )
    params = cv2.SimpleBlobDetector_Params()
    params.minArea = 4.0  # holes of a pegboard are a few pixels wide at 320×256
    params.maxArea = 0.05 * gray.size
    params.minDistBetweenBlobs = 2.0
    params.filterByColor = False  # polarity is handled by inversion below
    params.filterByInertia = True
    params.minInertiaRatio = 0.3
    detector = cv2.SimpleBlobDetector_create(params)
    if board.invert is True:
        candidates = [255 - gray]
    elif board.invert is False:
        candidates = [gray]
    else:
        candidates = [gray, 255 - gray]
    for img in candidates:
        ok, centers = cv2.findCirclesGrid(
            img, board.pattern_size, flags=flags, blobDetector=detector
        )
        if ok:
            return centers.reshape(-1, 2).astype(np.float32)
    return None


def _find_checkerboard(gray: np.ndarray, board: BoardSpec) -> np.ndarray | None:
    ok, corners = cv2.findChessboardCornersSB(
        gray, board.pattern_size, flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
    )
    if not ok:
        return None
    # the saddle-point refinement removes the bias SB leaves on strongly tilted boards
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
    corners = cv2.cornerSubPix(
        gray, corners.reshape(-1, 1, 2).astype(np.float32), (4, 4), (-1, -1), crit
    )
    return corners.reshape(-1, 2).astype(np.float32)


def detect_board(image: np.ndarray, board: BoardSpec) -> np.ndarray | None:
    """Find the board's points in one grey image.

    Args:
        image: ``(H, W)`` grey image, any dtype (counts, radiance, uint8).
        board: the target.

    Returns:
        ``(rows*cols, 2)`` float32 pixel coordinates ``(u, v)`` in the order of
        :meth:`BoardSpec.object_points`, or None where the board is not found.
    """
    if board.kind == "checkerboard":
        return _find_checkerboard(to_uint8(image), board)
    for gray in _circle_candidates(image):
        found = _find_circles(gray, board)
        if found is not None:
            return found
    return None
