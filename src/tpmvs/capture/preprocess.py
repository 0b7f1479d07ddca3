"""Raw frames of one view -> clean polarizer-angle images: averaging, offsets
(shutter frames), flat field, demosaicing, extinction-ratio correction,
undistortion and masks.

Thermal radiometry: ``clean = (mean(frames) - offset) / gain`` where ``offset`` is
the mean of the shutter frames (per view if given, else the capture's) and
``gain = (flat - offset_flat) / mean(flat - offset_flat)`` from optional
flat-field frames. The result stays in counts (``image_units``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from tpmvs.capture.layout import CameraSpec, Capture, angle_frames, list_images, read_stack
from tpmvs.errors import SceneError

if TYPE_CHECKING:
    from tpmvs.polarimetry.mask import EdgeFit


def demosaic_frame(
    raw: np.ndarray, layout: str | list, method: str = "superpixel"
) -> tuple[np.ndarray, np.ndarray]:
    """Demosaic a division-of-focal-plane frame (``layout``: a name or 2×2 degrees).

    Returns:
        ``(H/2, W/2, 4)`` (superpixel, centred) or ``(H, W, 4)`` (bilinear) images and their
        ``(4,)`` polarizer angles (radians, ascending).
    """
    from tpmvs.polarimetry import demosaic
    from tpmvs.polarimetry.mosaic import parse_layout

    lay = parse_layout("IMX250MZR" if layout is None else layout)
    d = demosaic(raw, lay, method=method)
    return d.images, d.angles_rad


@dataclass
class Radiometry:
    """Thermal offset and flat-field gain shared by all views (None = not given)."""

    offset: np.ndarray | None = None
    gain: np.ndarray | None = None


def load_radiometry(capture: Capture) -> Radiometry:
    """Read ``shutter/thermal_*`` and ``flat/thermal_*`` if the capture has them."""
    shutter = list_images(capture.root / "shutter", "thermal_*")
    flat = list_images(capture.root / "flat", "thermal_*")
    offset = read_stack(shutter, str(capture.root / "shutter")) if shutter else None
    gain = None
    if flat:
        f = read_stack(flat, str(capture.root / "flat")) - (0.0 if offset is None else offset)
        if np.any(f <= 0):
            raise SceneError(
                capture.root / "flat", "flat-field frames are not brighter than the shutter frames"
            )
        gain = f / f.mean()
    return Radiometry(offset, gain)


def _check_size(img: np.ndarray, size: tuple[int, int], where: Path) -> None:
    if (img.shape[1], img.shape[0]) != size:
        raise SceneError(
            where, f"image size {img.shape[::-1]} (W, H) differs from the calibrated {size}"
        )


def thermal_images(capture: Capture, i: int, rad: Radiometry, size: tuple[int, int]) -> np.ndarray:
    """Offset- and gain-corrected mean frames of view ``i`` at each angle, ``(H, W, A)``.

    Raises:
        SceneError: for a missing angle, mixed frame sizes, or a size that differs
            from the calibration's ``size`` (W, H), naming the file or folder.
    """
    spec = capture.thermal
    folder = capture.view_dir(i) / "thermal"
    groups = angle_frames(folder, spec.angles_deg)
    shutter = list_images(folder, "shutter_*")
    offset = read_stack(shutter, str(folder)) if shutter else rad.offset
    out = []
    for a in spec.angles_deg:
        img = read_stack(groups[a], str(folder), size)
        if offset is not None:
            if offset.shape != img.shape:
                raise SceneError(
                    shutter[0] if shutter else capture.root / "shutter",
                    "size differs from the frames",
                )
            img = img - offset
        if rad.gain is not None:
            img = img / rad.gain
        out.append(img)
    return np.stack(out, axis=-1)


def thermal_frames(
    capture: Capture, i: int, rad: Radiometry, size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """Clean thermal images of view ``i``, ``(H, W, A)``, and their angles (radians).

    ``"angles"`` cameras: :func:`thermal_images`. ``"mosaic"`` cameras: every image of
    ``views/<iii>/thermal/`` but ``shutter_*`` is a raw frame of the view; their mean,
    minus the offset and over the flat-field gain (both per raw pixel, before the
    four angles are separated), is demosaiced; ``size`` is the demosaiced camera's.
    """
    spec = capture.thermal
    if spec.kind != "mosaic":
        return thermal_images(capture, i, rad, size), np.deg2rad(spec.angles_deg)
    folder = capture.view_dir(i) / "thermal"
    shutter = list_images(folder, "shutter_*")
    files = [p for p in list_images(folder) if p not in shutter]
    raw = read_stack(files, str(folder))
    offset = read_stack(shutter, str(folder)) if shutter else rad.offset
    for what, corr in (("offset", offset), ("flat-field gain", rad.gain)):
        if corr is not None and corr.shape != raw.shape:
            raise SceneError(
                files[0], f"raw size {raw.shape[::-1]} differs from the {what}'s {corr.shape[::-1]}"
            )
    if offset is not None:
        raw = raw - offset
    if rad.gain is not None:
        raw = raw / rad.gain
    images, angles = demosaic_frame(raw, spec.layout, spec.demosaic)
    _check_size(images[..., 0], size, files[0])
    return images, np.asarray(angles, np.float64)


def visible_images(
    capture: Capture, i: int, size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """Mean visible frames of view ``i`` scaled to [0, 1], ``(h, w, A)`` and angles (rad).

    Mosaic cameras: every image of ``views/<iii>/visible/`` is a raw frame of the
    same view (averaged, then demosaiced). Angle cameras: ``<aaa>_<k>.png``.
    """
    spec = capture.visible
    assert spec is not None
    folder = capture.view_dir(i) / "visible"
    full = float(2 ** int(capture.meta["visible"].get("bits", 8)) - 1)
    if spec.kind == "mosaic":
        files = list_images(folder)
        if not files:
            raise SceneError(folder, "no raw visible frames")
        raw = read_stack(files, str(folder))
        _check_bits(raw, full, files[0])  # the sensor's values (interpolation may overshoot)
        images, angles = demosaic_frame(raw, spec.layout, spec.demosaic)
        where = files[0]
    else:
        groups = angle_frames(folder, spec.angles_deg)
        images = np.stack(
            [read_stack(groups[a], str(folder), size) for a in spec.angles_deg], axis=-1
        )
        angles = np.deg2rad(spec.angles_deg)
        where = groups[spec.angles_deg[0]][0]
    _check_size(images[..., 0], size, where)
    if spec.kind != "mosaic":
        _check_bits(images, full, where)
    return images / full, np.asarray(angles, np.float64)


def _check_bits(values: np.ndarray, full: float, where) -> None:
    if values.max() > full:
        raise SceneError(
            where,
            f"has values up to {values.max():.0f} > 2^bits - 1 = {full:.0f}; set visible.bits",
        )


def correct_extinction(
    images: np.ndarray, angles: np.ndarray, spec: CameraSpec
) -> tuple[np.ndarray, np.ndarray]:
    """Undo the polarizer's extinction ratio ``r`` (diattenuation ``d = (r-1)/(r+1)``).

    A real polarizer passes ``½ (s0 + d (s1 cos 2α + s2 sin 2α))``; the ideal
    images are ``s0/2 + (I - s0/2) / d``, which keeps what the Stokes model does
    not explain (noise, misalignment) instead of replacing the measurements by
    their fit. With an ideal polarizer (``r`` None) the images pass unchanged.

    Returns:
        Stokes ``(H, W, 3)`` and the ideal-polarizer images ``(H, W, A)``.
    """
    from tpmvs.polarimetry import stokes_from_polarizer_images

    er = spec.extinction_ratio
    stokes = stokes_from_polarizer_images(images, angles, er)
    if er is None:
        return stokes, images
    d = (er - 1.0) / (er + 1.0)
    half = 0.5 * stokes[..., :1]
    return stokes, half + (images - half) / d


class Undistorter:
    """Remaps images of a calibrated camera onto the same ``K`` without distortion."""

    def __init__(self, K: np.ndarray, dist: np.ndarray, width: int, height: int) -> None:
        self.maps = cv2.initUndistortRectifyMap(K, dist, None, K, (width, height), cv2.CV_32FC1)

    def __call__(self, img: np.ndarray, nearest: bool = False) -> np.ndarray:
        """Undistort ``(H, W)`` or ``(H, W, C)`` (any C); outside the image -> 0."""
        interp = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
        src = np.asarray(img, np.float32)
        chans = [src] if src.ndim == 2 else [src[..., c] for c in range(src.shape[-1])]
        out = [
            cv2.remap(c, *self.maps, interp, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            for c in chans
        ]
        return out[0] if src.ndim == 2 else np.stack(out, axis=-1)


def view_mask(
    capture: Capture, i: int, camera: str, stokes: np.ndarray, undistort: Undistorter
) -> tuple[np.ndarray, EdgeFit]:
    """Object mask of one view: ``views/<iii>/mask_<camera>.png`` (raw geometry,
    undistorted here) if the user gave one, else :func:`~tpmvs.polarimetry.thermal_mask`
    of the undistorted ``(H, W, 3)`` Stokes image: a cut in s0 whose edge pixels a
    thermal camera behind a rotating polarizer decides by their coverage, read from
    the emission's DoLP. The mask stays the cut for a visible camera (its DoLP is
    reflection's) and for a mosaic (demosaicing makes false polarization at edges).
    Returns the mask and how its edge was decided (a user's mask: reason ``"user
    mask"``).

    Raises:
        SceneError: naming the mask file (or view) when the mask is empty.
    """
    from tpmvs.polarimetry import thermal_mask
    from tpmvs.polarimetry.mask import EdgeFit

    s0 = stokes[..., 0]
    user = capture.view_dir(i) / f"mask_{camera}.png"
    spec = getattr(capture, camera)
    if user.is_file():
        raw = cv2.imread(str(user), cv2.IMREAD_GRAYSCALE)
        if raw is None:
            raise SceneError(user, "not a readable PNG mask")
        if spec is not None and spec.kind == "mosaic" and raw.shape != s0.shape:
            raw = raw[::2, ::2]  # a mask drawn on the raw frame
        if raw.shape != s0.shape:
            raise SceneError(
                user, f"size {raw.shape[::-1]} differs from the images' {s0.shape[::-1]}"
            )
        m = undistort((raw > 127).astype(np.float32), nearest=True) > 0.5
        if not m.any():
            raise SceneError(user, f"the {camera} mask of view {i} is empty")
        return m, EdgeFit(False, "user mask")
    brighter = capture.meta.get(camera, {}).get("object_brighter", True)
    valid = undistort(np.ones_like(s0), nearest=True) > 0.5
    # the undistortion's empty border reads as the room: no edge, no polarization
    fill = np.where(valid[..., None], stokes, np.median(stokes[valid], axis=0))
    why = "visible camera" if camera != "thermal" else "mosaic camera"
    if camera != "thermal" or spec.kind == "mosaic":
        fill = fill[..., 0]
    m, fit = thermal_mask(fill, object_hotter=brighter, level=spec.mask_level, return_fit=True)
    if fit.reason == "s0 only":
        fit = EdgeFit(False, why)
    m &= valid
    if not m.any():
        side = "warmer" if brighter else "colder"
        raise SceneError(
            capture.view_dir(i),
            f"the {camera} mask of view {i} is empty: no {side} object stands out of the "
            f"background in s0 (capture.json's {camera}.object_brighter says which; or "
            f"give {user.name})",
        )
    return m, fit
