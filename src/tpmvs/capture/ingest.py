"""``tpmvs ingest``: a capture folder -> a ``tpmvs-scene/1`` folder.

Everything is computed in memory first; the scene is written by
:func:`tpmvs.data.io.write_scene` (temporary folder, then rename), so a failure
leaves an existing SCENE untouched. Besides the scene, ``SCENE/capture/`` holds
the calibration used, ``ingest.json`` (reprojection errors, turntable angles,
mask sizes) and ``aolp_contact_sheet.png``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from tpmvs._atomic import atomic_write_text
from tpmvs._lock import locks_folder
from tpmvs.capture import preprocess as P
from tpmvs.capture.boards import to_uint8
from tpmvs.capture.layout import Capture, list_images, load_capture, read_image
from tpmvs.capture.rig import (
    RigCalibration,
    calibrate_capture,
    calibration_to_dict,
    grey_for_detection,
    load_calibration,
    save_calibration,
)
from tpmvs.capture.sheet import contact_sheet
from tpmvs.capture.turntable import MarkerBoard, TurntableResult, compose_stereo, estimate_turntable
from tpmvs.data.hull import visual_hull_scale_mat
from tpmvs.errors import InputError, SceneError
from tpmvs.geometry import Camera


@dataclass
class IngestReport:
    """What ``ingest_capture`` did (also saved as ``SCENE/capture/ingest.json``)."""

    scene: Path
    calibration: dict[str, Any]
    turntable: dict[str, Any] | None = None
    mask_pixels: dict[str, list[int]] = field(default_factory=dict)
    mask_edges: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Per camera: how many views had their mask's edge decided by coverage, why the
    others did not, and the refractive index fitted (median, range)."""
    contact_sheet: Path | None = None


def _rig(capture: Capture, recalibrate: bool) -> RigCalibration:
    path = capture.root / "calibration.json"
    if path.is_file() and not recalibrate:
        return load_calibration(path)
    rig = calibrate_capture(capture)
    save_calibration(path, rig)
    return rig


def _marker_image(capture: Capture, i: int) -> tuple[str, np.ndarray]:
    files = list_images(capture.view_dir(i), "markers.*")
    if not files:
        files = list_images(capture.view_dir(i) / "visible")
    if not files:
        raise SceneError(
            capture.view_dir(i), "no markers.png (or visible frame) to find the ArUco markers in"
        )
    return str(files[0]), to_uint8(grey_for_detection(capture.visible, read_image(files[0])))


def _poses(
    capture: Capture, rig: RigCalibration
) -> tuple[np.ndarray, np.ndarray, TurntableResult | None]:
    """World-to-visible (or world-to-thermal without a visible camera) ``R``, ``t``."""
    if capture.poses != "aruco":
        M = np.asarray(capture.poses, np.float64)
        if M.shape != (capture.n_views, 4, 4) or not np.all(np.isfinite(M)):
            raise SceneError(
                capture.root / "capture.json",
                f"poses must be {capture.n_views} finite 4x4 matrices",
            )
        return M[:, :3, :3], M[:, :3, 3], None
    if capture.visible is None or rig.visible is None:
        raise SceneError(
            capture.root / "capture.json", "poses 'aruco' need a calibrated visible camera"
        )
    try:
        board = MarkerBoard.from_dict(capture.markers)
    except InputError as e:
        raise SceneError(capture.root / "capture.json", str(e)) from e
    images = [_marker_image(capture, i) for i in range(capture.n_views)]
    res = estimate_turntable(images, board, rig.visible.K, rig.visible.dist)
    return res.R, res.t, res


def _thermal_poses(
    capture: Capture, rig: RigCalibration, R: np.ndarray, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    if capture.visible is None:
        return R, t
    if rig.stereo is None:
        raise SceneError(
            capture.root / "calibration.json", "has no stereo extrinsics thermal<->visible"
        )
    return compose_stereo(R, t, rig.stereo.R_s, rig.stereo.t_s)


def _edge_summary(fits: list) -> dict[str, Any]:
    """What :class:`~tpmvs.polarimetry.mask.EdgeFit` says over the views, for the report."""
    from collections import Counter

    etas = [f.eta for f in fits if f.by_coverage and f.eta is not None]
    out: dict[str, Any] = {
        "views": len(fits),
        "by_coverage": sum(f.by_coverage for f in fits),
        "not_why": dict(Counter(f.reason for f in fits if not f.by_coverage)),
    }
    if etas:
        out["eta_median"] = float(np.median(etas))
        out["eta_range"] = [float(min(etas)), float(max(etas))]
    return out


def _modality_arrays(capture: Capture, rig: RigCalibration, name: str) -> tuple[Any, ...]:
    """``images (N,H,W,A)``, ``stokes (N,H,W,3)``, ``masks (N,H,W)``, ``angles (A,)``, and
    the masks' edge summary (:func:`_edge_summary`)."""
    spec, cal = getattr(capture, name), getattr(rig, name)
    if cal is None:
        raise SceneError(capture.root / "calibration.json", f"has no {name} camera")
    und = P.Undistorter(cal.K, cal.dist, cal.width, cal.height)
    rad = P.load_radiometry(capture) if name == "thermal" else None
    imgs, stks, masks, fits = [], [], [], []
    for i in tqdm(
        range(capture.n_views), desc=f"ingest {name}", unit="view", leave=False, disable=None
    ):
        if name == "thermal":
            raw, angles = P.thermal_frames(capture, i, rad, (cal.width, cal.height))
        else:
            raw, angles = P.visible_images(capture, i, (cal.width, cal.height))
        stokes, ideal = P.correct_extinction(raw, angles, spec)
        stokes, ideal = und(stokes), und(ideal)
        m, fit = P.view_mask(capture, i, name, stokes, und)
        masks.append(m)
        fits.append(fit)
        imgs.append(ideal)
        stks.append(stokes)
    angles = np.asarray(angles, np.float64)
    return np.stack(imgs), np.stack(stks), np.stack(masks), angles, _edge_summary(fits)


@locks_folder("scene_dir")
def ingest_capture(
    capture_dir: str | Path, scene_dir: str | Path, force: bool = False, recalibrate: bool = False
) -> IngestReport:
    """Turn a capture folder into a scene folder (see ``docs/capture.md``).

    Args:
        capture_dir: the ``tpmvs-capture/1`` folder.
        scene_dir: the scene folder to write.
        force: replace an existing ``scene_dir`` (atomically).
        recalibrate: calibrate again even if ``calibration.json`` exists.

    Raises:
        SceneError: if ``scene_dir`` exists and ``force`` is False, or any file of
            the capture is missing or malformed (naming it).
    """
    from tpmvs.data.io import write_scene
    from tpmvs.data.types import Modality, Scene
    from tpmvs.data.writer import check_replaceable, staged_folder

    scene_dir = Path(scene_dir)
    if scene_dir.exists() and not force:
        raise SceneError(
            scene_dir,
            "exists; pass --force to replace it (the old one is kept until the new is ready)",
        )
    check_replaceable(scene_dir)  # now, not after minutes of calibration and posing
    capture = load_capture(capture_dir)
    rig = _rig(capture, recalibrate)
    Rv, tv, tt = _poses(capture, rig)
    Rt, tth = _thermal_poses(capture, rig, Rv, tv)
    poses = {"thermal": (Rt, tth), "visible": (Rv, tv)}
    names = ["thermal"] + (
        ["visible"] if capture.visible and capture.visible.kind != "intensity" else []
    )
    arrays = {n: _modality_arrays(capture, rig, n) for n in names}
    cams = {
        n: [
            Camera(getattr(rig, n).K, R, t, getattr(rig, n).width, getattr(rig, n).height)
            for R, t in zip(*poses[n])
        ]
        for n in names
    }
    scale_mat = _scale_mat(capture, cams["thermal"], arrays["thermal"][2])
    mods = {}
    for n in names:
        images, stokes, masks, angles, _ = arrays[n]
        spec = getattr(capture, n)
        meta = {
            "image_units": spec.image_units
            if n == "thermal"
            else "relative (raw counts / full scale)"
        }
        meta["source"] = "tpmvs ingest"
        if n == "thermal":  # counts -> radiance from references of known temperature
            from tpmvs.capture.radiometry import learn_radiometry

            entry = (capture.meta.get("thermal") or {}).get("radiometry")
            learned = learn_radiometry(entry, images, masks, capture.root / "capture.json")
            if learned is not None:
                meta["radiometry"] = learned
        mods[n] = Modality(
            n, cams[n], scale_mat, masks, stokes=stokes, images=images, angles_rad=angles, meta=meta
        )
    scene_meta = {
        "units": capture.meta.get("units", "m"),
        "capture": str(Path(capture_dir).resolve()),
    }
    scene = Scene(scene_dir, scene_meta, mods["thermal"], mods.get("visible"))
    report = IngestReport(scene_dir, calibration_to_dict(rig))
    if tt is not None:
        report.turntable = {
            "angles_deg": tt.angles_deg.tolist(),
            "rms_px": tt.rms_px,
            "pnp_rms_px": tt.pnp_rms_px,
            "per_view_rms_px": tt.per_view_rms_px,
            "axis_world": [0.0, 0.0, 1.0],
        }
    report.mask_pixels = {n: arrays[n][2].sum(axis=(1, 2)).astype(int).tolist() for n in names}
    report.mask_edges = {n: arrays[n][4] for n in names}
    with staged_folder(scene_dir) as staged:  # the scene and its extras appear together
        write_scene(staged, scene)
        _write_extras(staged, report, {n: arrays[n][1:3] for n in names})
    return report


def _scale_mat(capture: Capture, cams: list[Camera], masks: np.ndarray) -> np.ndarray:
    bs = capture.meta.get("bounding_sphere")
    if bs is not None:
        S = np.eye(4)
        S[:3, :3] *= float(bs["radius"])
        S[:3, 3] = np.asarray(bs["center"], np.float64)
        return S
    try:
        return visual_hull_scale_mat(cams, masks)
    except InputError as e:
        raise SceneError(capture.root / "capture.json", f"{e}; or give a bounding_sphere") from e


def _write_extras(
    scene_dir: Path, report: IngestReport, arrays: dict[str, tuple[np.ndarray, np.ndarray]]
) -> None:
    out = scene_dir / "capture"
    out.mkdir(exist_ok=True)
    _write_json(out / "calibration.json", report.calibration)
    stokes, masks = arrays["thermal"]
    name = contact_sheet(out / "aolp_contact_sheet.png", stokes, masks).name
    report.contact_sheet = report.scene / "capture" / name  # where it lands, not the staging
    _write_json(
        out / "ingest.json", {k: v for k, v in report.__dict__.items() if k != "calibration"}
    )


def _write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, default=str))
