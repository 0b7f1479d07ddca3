"""The capture folder (``tpmvs-capture/1``): reading ``capture.json`` and finding files.

See ``docs/capture.md`` for the layout. Everything here validates as it reads and
raises :class:`~tpmvs.errors.SceneError` naming the file at fault.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from tpmvs._limits import check_image_header
from tpmvs._safe_json import read_json
from tpmvs.capture.boards import BoardSpec
from tpmvs.errors import InputError, SceneError

CAPTURE_FORMAT = "tpmvs-capture/1"
IMAGE_EXTS = (".tif", ".tiff", ".png", ".pgm")
CAMERA_KINDS = ("angles", "mosaic", "intensity")
_FRAME = re.compile(r"^(\d{3})_(\d+)$")


@dataclass
class CameraSpec:
    """One camera of the rig, as ``capture.json`` describes it.

    Attributes:
        name: ``"thermal"`` or ``"visible"``.
        kind: ``"angles"`` (one frame per polarizer angle, rotating polarizer),
            ``"mosaic"`` (division-of-focal-plane raw frames, demosaiced) or
            ``"intensity"`` (plain grey images: markers only, no modality written).
        angles_deg: polarizer angles of ``"angles"`` cameras, whole degrees.
        extinction_ratio: polarizer extinction ratio (Tmax/Tmin), None for ideal.
        layout: mosaic layout of ``"mosaic"`` cameras: ``"IMX250MZR"`` or 2×2 angles
            in degrees, ``layout[row][col]``.
        demosaic: for ``"mosaic"`` cameras, ``"centred"`` (the thermal camera's
            default: the camera lives at half the raw resolution, every angle
            interpolated to the super-pixel's centre), ``"superpixel"`` (the visible
            camera's default: the same pixels, each angle where its sample lies) or
            ``"bilinear"`` (full resolution).
        image_units: what the written images hold (e.g. ``"counts"``).
        calibration_board: the board its intrinsics are calibrated from.
        mask_level: where threshold masks cut between the room's level (0) and the
            object's (1) (:func:`tpmvs.polarimetry.thermal_mask`'s ``level``).
    """

    name: str
    kind: str
    angles_deg: list[int] = field(default_factory=list)
    extinction_ratio: float | None = None
    layout: str = "IMX250MZR"
    demosaic: str = "superpixel"
    image_units: str = "counts"
    calibration_board: BoardSpec | None = None
    mask_level: float = 0.3


@dataclass
class Capture:
    """A parsed capture folder.

    Attributes:
        root: the folder.
        meta: ``capture.json`` as read.
        thermal: the thermal camera; ``visible`` the visible one (or None).
        stereo_board: board of the stereo pairs (defaults to the thermal board).
        n_views: number of turntable views (``views/000`` ...).
        markers: ArUco board entry of ``capture.json`` (or None).
        poses: ``"aruco"`` or an explicit list of world-to-visible 4×4 matrices.
    """

    root: Path
    meta: dict[str, Any]
    thermal: CameraSpec
    visible: CameraSpec | None
    stereo_board: BoardSpec | None
    n_views: int
    markers: dict[str, Any] | None
    poses: Any

    def view_dir(self, i: int) -> Path:
        return self.root / "views" / f"{i:03d}"


def _camera(d: Any, name: str) -> CameraSpec:
    if not isinstance(d, dict):
        raise InputError(name, f"must be an object, got {d!r}")
    kind = d.get("kind", "angles" if name == "thermal" else "intensity")
    if kind not in CAMERA_KINDS:
        raise InputError(f"{name}.kind", f"must be one of {CAMERA_KINDS}, got {kind!r}")
    raw = d.get("polarizer_angles_deg", [0, 45, 90, 135])
    if not isinstance(raw, list) or not all(
        isinstance(a, (int, float)) and not isinstance(a, bool) and a == int(a) for a in raw
    ):
        raise InputError(
            f"{name}.polarizer_angles_deg", f"must be a list of whole degrees, got {raw!r}"
        )
    angles = [int(a) for a in raw]
    bits = d.get("bits", 8)
    if isinstance(bits, bool) or not isinstance(bits, int) or not 1 <= bits <= 16:
        raise InputError(f"{name}.bits", f"must be a bit depth from 1 to 16, got {bits!r}")
    if kind == "angles" and len({a % 180 for a in angles}) < 3:
        raise InputError(
            f"{name}.polarizer_angles_deg",
            f"needs at least 3 distinct angles mod 180 to determine linear Stokes, got {angles}",
        )
    er = d.get("extinction_ratio")
    if er is not None and (isinstance(er, bool) or not isinstance(er, (int, float)) or not er > 1):
        raise InputError(f"{name}.extinction_ratio", f"must be > 1 (Tmax/Tmin), got {er!r}")
    from tpmvs.polarimetry.mask import DEFAULT_LEVEL

    level = d.get("mask_level", DEFAULT_LEVEL)
    if isinstance(level, bool) or not isinstance(level, (int, float)) or not 0 < level < 1:
        raise InputError(f"{name}.mask_level", f"must lie in (0, 1), got {level!r}")
    # centred for the thermal camera (benchmarks/results/mosaic.md); the visible images
    # are stored in [0, 1], and interpolation may overshoot a saturated sensor's range
    default = "centred" if name == "thermal" else "superpixel"
    layout, demosaic = d.get("layout", "IMX250MZR"), d.get("demosaic", default)
    if kind == "mosaic":
        _check_mosaic(name, layout, demosaic)
    board = d.get("calibration_board")
    return CameraSpec(
        name=name,
        kind=kind,
        angles_deg=angles if kind == "angles" else [],
        extinction_ratio=None if er is None else float(er),
        layout=layout,
        demosaic=demosaic,
        image_units=d.get("image_units", "counts"),
        calibration_board=None
        if board is None
        else BoardSpec.from_dict(board, f"{name}.calibration_board"),
        mask_level=float(level),
    )


def _check_mosaic(name: str, layout: Any, demosaic: Any) -> None:
    from tpmvs.polarimetry.mosaic import DEMOSAIC_METHODS, parse_layout

    parse_layout(layout, f"{name}.layout")  # InputError naming the field
    if demosaic not in DEMOSAIC_METHODS:
        raise InputError(f"{name}.demosaic", f"must be one of {DEMOSAIC_METHODS}, got {demosaic!r}")


def load_capture(root: str | Path) -> Capture:
    """Parse ``root/capture.json`` and check that the view folders exist.

    Raises:
        SceneError: naming ``capture.json`` or the missing folder.
    """
    root = Path(root)
    path = root / "capture.json"
    if not path.is_file():
        raise SceneError(path, "missing: a capture folder needs a capture.json (docs/capture.md)")
    meta = read_json(path)
    if meta.get("format") != CAPTURE_FORMAT:
        raise SceneError(path, f"format must be {CAPTURE_FORMAT!r}, got {meta.get('format')!r}")
    try:
        thermal = _camera(meta.get("thermal", {}), "thermal")
        visible = None if meta.get("visible") is None else _camera(meta["visible"], "visible")
        sb = meta.get("stereo_board")
        stereo = BoardSpec.from_dict(sb, "stereo_board") if sb else thermal.calibration_board
    except InputError as e:
        raise SceneError(path, str(e)) from e
    views = sorted(p for p in (root / "views").glob("[0-9][0-9][0-9]") if p.is_dir())
    n = meta.get("views", len(views))
    if "views" in meta and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
        raise SceneError(path, f"views: must be a positive number of views, got {n!r}")
    if n < 1:
        raise SceneError(root / "views", "no view folders (views/000, views/001, ...)")
    for i in range(n):
        if not (root / "views" / f"{i:03d}").is_dir():
            raise SceneError(root / "views" / f"{i:03d}", f"missing: capture.json says {n} views")
    _check_bounding_sphere(path, meta.get("bounding_sphere"))
    if meta.get("markers") is not None:  # checked now, not after minutes of calibration
        from tpmvs.capture.turntable import MarkerBoard

        try:
            MarkerBoard.from_dict(meta["markers"])
        except InputError as e:
            raise SceneError(path, str(e)) from e
    poses = meta.get("poses", "aruco")
    if poses != "aruco" and (not isinstance(poses, list) or len(poses) != n):
        raise SceneError(
            path, f"poses must be 'aruco' or a list of {n} 4x4 world-to-visible matrices"
        )
    return Capture(root, meta, thermal, visible, stereo, n, meta.get("markers"), poses)


def _check_bounding_sphere(path: Path, bs: Any) -> None:
    if bs is None:
        return
    ok = isinstance(bs, dict)
    try:
        ok = ok and float(bs["radius"]) > 0 and np.asarray(bs["center"], float).shape == (3,)
        ok = ok and bool(np.all(np.isfinite(bs["center"])))
    except (KeyError, TypeError, ValueError):
        ok = False
    if not ok:
        raise SceneError(
            path, f"bounding_sphere must be {{'center': [x, y, z], 'radius': r > 0}}, got {bs!r}"
        )


def read_image(path: Path) -> np.ndarray:
    """Read one raw frame as float64 ``(H, W)`` (colour PNGs are averaged to grey).

    Raises:
        SceneError: if the file is missing, unreadable or holds non-finite values.
    """
    path = Path(path)
    if not path.is_file():
        raise SceneError(path, "missing")
    check_image_header(path)  # a huge frame is refused from its header, not decoded
    if path.suffix.lower() in (".tif", ".tiff"):
        import tifffile

        try:
            img = tifffile.imread(path)
        except Exception as e:  # tifffile raises many kinds
            raise SceneError(path, f"not a readable TIFF ({e})") from e
    else:
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise SceneError(path, "not a readable image")
    img = np.asarray(img, dtype=np.float64)
    if img.ndim == 3:
        img = img[..., :3].mean(axis=2)
    if img.ndim != 2:
        raise SceneError(path, f"expected a 2-D grey image, got shape {img.shape}")
    if not np.all(np.isfinite(img)):
        raise SceneError(path, "contains NaN or infinite pixels")
    return img


def list_images(folder: Path, pattern: str = "*") -> list[Path]:
    """Sorted image files of ``folder`` matching ``pattern`` (empty if no folder)."""
    return sorted(p for p in Path(folder).glob(pattern) if p.suffix.lower() in IMAGE_EXTS)


def read_stack(paths: list[Path], what: str, size: tuple[int, int] | None = None) -> np.ndarray:
    """Read frames of one size and return their mean ``(H, W)``.

    Args:
        paths: the frames.
        what: folder named when there is no frame.
        size: the expected ``(W, H)`` (e.g. the calibrated camera's), or None.

    Raises:
        SceneError: naming the first file whose size differs from ``size``, or
            (without ``size``) from the first file's.
    """
    if not paths:
        raise SceneError(Path(what), "no frames found")
    first = _sized(paths[0], size)
    acc = first.copy()
    for p in paths[1:]:
        img = _sized(p, size)
        if img.shape != first.shape:
            raise SceneError(
                p,
                f"size {img.shape[::-1]} differs from {paths[0].name}'s {first.shape[::-1]} (W, H)",
            )
        acc += img
    return acc / len(paths)


def _sized(path: Path, size: tuple[int, int] | None) -> np.ndarray:
    img = read_image(path)
    if size is not None and img.shape[::-1] != tuple(size):
        w, h = size
        raise SceneError(
            path, f"is {img.shape[1]}x{img.shape[0]} pixels, the camera is {w}x{h} (W x H)"
        )
    return img


def angle_frames(folder: Path, angles_deg: list[int]) -> dict[int, list[Path]]:
    """Frames ``<aaa>_<k>.<ext>`` of ``folder`` grouped by polarizer angle.

    Raises:
        SceneError: naming the folder and the angle for which no frame exists.
    """
    groups: dict[int, list[Path]] = {a: [] for a in angles_deg}
    for p in list_images(folder):
        m = _FRAME.match(p.stem)
        if m and int(m.group(1)) in groups:
            groups[int(m.group(1))].append(p)
    for a, files in groups.items():
        if not files:
            raise SceneError(
                folder, f"no frame for polarizer angle {a} deg (expected {a:03d}_<k>.tiff)"
            )
    return groups
