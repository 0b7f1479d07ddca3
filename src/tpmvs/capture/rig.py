"""Calibrating a whole capture folder and the ``calibration.json`` file.

``calibration.json`` (``tpmvs-calibration/1``) holds, per camera, ``K`` (3×3, px),
``dist`` (OpenCV k1 k2 p1 p2 k3), ``width``/``height``, the reprojection RMS
overall and per image, and the images where the board was not found; and under
``stereo`` the rigid transform ``x_thermal = R_s x_visible + t_s`` (metres).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tpmvs._atomic import atomic_write_text
from tpmvs._safe_json import read_json
from tpmvs.capture.calibration import (
    CameraCalibration,
    StereoCalibration,
    calibrate_intrinsics,
    calibrate_stereo,
)
from tpmvs.capture.layout import CameraSpec, Capture, list_images, read_image
from tpmvs.errors import SceneError

CALIBRATION_FORMAT = "tpmvs-calibration/1"


@dataclass
class RigCalibration:
    """Intrinsics of both cameras and the stereo extrinsics (visible may be None)."""

    thermal: CameraCalibration
    visible: CameraCalibration | None = None
    stereo: StereoCalibration | None = None


def grey_for_detection(spec: CameraSpec, image: np.ndarray) -> np.ndarray:
    """The grey image a camera's board and marker detection runs on.

    Mosaic (division-of-focal-plane) frames are demosaiced and their four
    channels averaged, so every image of that camera, calibration included, lives
    at the demosaiced resolution (``(H/2, W/2)`` for superpixel demosaicing).
    """
    if spec.kind != "mosaic":
        return image
    from tpmvs.capture.preprocess import demosaic_frame

    images, _ = demosaic_frame(image, spec.layout, spec.demosaic)
    return images.mean(axis=-1)


def _stereo_pairs(capture: Capture) -> list[tuple[str, Path, Path]]:
    folder = capture.root / "calibration" / "stereo"
    vis_files = list_images(folder, "*_visible.*")
    if not vis_files:
        raise SceneError(folder, "no stereo pairs (<k>_visible.png + <k>_thermal.tiff)")
    pairs = []
    for v in vis_files:
        key = v.stem[: -len("_visible")]
        th = list_images(folder, f"{key}_thermal.*")
        if not th:
            raise SceneError(v, f"has no partner {key}_thermal.* in the same folder")
        pairs.append((key, v, th[0]))
    if capture.stereo_board is None:
        raise SceneError(capture.root / "capture.json", "stereo_board is not given")
    return pairs


def calibrate_capture(capture: Capture, stereo_in_intrinsics: bool = True) -> RigCalibration:
    """Run every calibration the capture folder provides images for.

    Reads ``calibration/thermal/*``, ``calibration/visible/*`` and the pairs
    ``calibration/stereo/<k>_visible.*`` + ``<k>_thermal.*``.

    Args:
        capture: the parsed capture folder.
        stereo_in_intrinsics: also use each camera's half of the stereo pairs
            for its intrinsics (more views of the board: a better K, and the
            stereo depth error follows the focal-length errors of both cameras).

    Raises:
        SceneError: naming the folder with no images, or the files at fault.
    """
    cal = capture.root / "calibration"
    pairs = _stereo_pairs(capture) if capture.visible is not None else []
    specs = [capture.thermal] + ([capture.visible] if capture.visible else [])
    out: dict[str, CameraCalibration] = {}
    read: dict[Path, np.ndarray] = {}
    for spec in specs:
        if spec.calibration_board is None:
            raise SceneError(
                capture.root / "capture.json", f"{spec.name}.calibration_board is not given"
            )
        files = list_images(cal / spec.name)
        if not files:
            raise SceneError(cal / spec.name, "no calibration images")
        boards = [spec.calibration_board] * len(files)
        if stereo_in_intrinsics:
            extra = [v if spec.name == "visible" else t for _, v, t in pairs]
            files, boards = files + extra, boards + [capture.stereo_board] * len(extra)
        images = []
        for p in files:
            read[p] = grey_for_detection(spec, read_image(p))
            images.append((str(p), read[p]))
        out[spec.name] = calibrate_intrinsics(images, boards)
    stereo = None
    if capture.visible is not None:

        def get(spec: CameraSpec, p: Path) -> np.ndarray:
            return read[p] if p in read else grey_for_detection(spec, read_image(p))

        imgs = [(k, get(capture.visible, v), get(capture.thermal, t)) for k, v, t in pairs]
        stereo = calibrate_stereo(imgs, capture.stereo_board, out["visible"], out["thermal"])
    return RigCalibration(out["thermal"], out.get("visible"), stereo)


def _cam_json(c: CameraCalibration) -> dict[str, Any]:
    return {
        "K": c.K.tolist(),
        "dist": c.dist.tolist(),
        "width": c.width,
        "height": c.height,
        "rms_px": c.rms_px,
        "per_image_rms_px": c.per_image_rms_px,
        "rejected": c.rejected,
    }


def _cam_from(d: dict[str, Any]) -> CameraCalibration:
    return CameraCalibration(
        K=np.asarray(d["K"], np.float64).reshape(3, 3),
        dist=np.asarray(d.get("dist", [0.0] * 5), np.float64).ravel(),
        width=int(d["width"]),
        height=int(d["height"]),
        rms_px=float(d.get("rms_px", float("nan"))),
        per_image_rms_px=dict(d.get("per_image_rms_px", {})),
        rejected=list(d.get("rejected", [])),
    )


def calibration_to_dict(rig: RigCalibration) -> dict[str, Any]:
    d: dict[str, Any] = {"format": CALIBRATION_FORMAT, "thermal": _cam_json(rig.thermal)}
    if rig.visible is not None:
        d["visible"] = _cam_json(rig.visible)
    if rig.stereo is not None:
        s = rig.stereo
        d["stereo"] = {
            "convention": "x_thermal = R_s @ x_visible + t_s",
            "R_s": s.R_s.tolist(),
            "t_s": s.t_s.tolist(),
            "rms_px": s.rms_px,
            "per_pair_rms_px": s.per_pair_rms_px,
            "rejected": s.rejected,
        }
    return d


def save_calibration(path: str | Path, rig: RigCalibration) -> None:
    """Write ``calibration.json`` atomically (temporary file, then ``os.replace``)."""
    atomic_write_text(path, json.dumps(calibration_to_dict(rig), indent=2))


def load_calibration(path: str | Path) -> RigCalibration:
    """Read ``calibration.json``, naming the file on any fault."""
    path = Path(path)
    if not path.exists():
        raise SceneError(path, "missing: run `tpmvs calibrate CAPTURE` first")
    d = read_json(path)
    try:
        if d.get("format") != CALIBRATION_FORMAT:
            raise ValueError(f"format must be {CALIBRATION_FORMAT!r}, got {d.get('format')!r}")
        thermal = _cam_from(d["thermal"])
        visible = _cam_from(d["visible"]) if "visible" in d else None
        stereo = None
        if "stereo" in d:
            s = d["stereo"]
            stereo = StereoCalibration(
                R_s=np.asarray(s["R_s"], np.float64).reshape(3, 3),
                t_s=np.asarray(s["t_s"], np.float64).reshape(3),
                rms_px=float(s.get("rms_px", float("nan"))),
                per_pair_rms_px=dict(s.get("per_pair_rms_px", {})),
                rejected=list(s.get("rejected", [])),
            )
    except FileNotFoundError as e:
        raise SceneError(path, "missing: run `tpmvs calibrate CAPTURE` first") from e
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise SceneError(path, f"not a valid calibration file ({e})") from e
    return RigCalibration(thermal, visible, stereo)
