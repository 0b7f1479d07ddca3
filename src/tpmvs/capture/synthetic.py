"""A synthetic capture folder with known ground truth: the rig of the paper rendered
with OpenCV conventions (boards by homography, blur, noise, lens distortion).

``make_synthetic_capture(root)`` writes a complete ``tpmvs-capture/1`` folder
(calibration images of both cameras, stereo pairs of the heated circle grid,
turntable views with ArUco markers and a hot polarized sphere) and returns the
truth; ``truth.json`` beside ``capture.json`` holds the same. Used by the tests
and by the worked example of ``docs/capture.md``:
``python -m tpmvs.capture.synthetic OUT``.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from tpmvs.capture.boards import BoardSpec
from tpmvs.capture.synth_render import (
    SampleGrid,
    board_texture,
    marker_texture,
    render_sphere_stokes,
    render_texture,
)
from tpmvs.capture.turntable import MarkerBoard
from tpmvs.geometry import look_at

PPM = 4000.0  # texture pixels per metre
THERMAL_BOARD = BoardSpec("circles_asymmetric", 11, 4, 0.02)
VISIBLE_BOARD = BoardSpec("checkerboard", 6, 9, 0.03)
MARKERS = MarkerBoard("DICT_4X4_50", 5, 5, 0.03, 0.006)
K_T = np.array([[400.0, 0, 161.2], [0, 401.0, 126.4], [0, 0, 1]])
D_T = np.array([-0.15, 0.08, 0.0008, -0.0006, 0.0])
K_V = np.array([[820.0, 0, 318.5], [0, 819.0, 242.3], [0, 0, 1]])
D_V = np.array([-0.06, 0.03, 0.0, 0.0, 0.0])
R_S = Rotation.from_euler("xyz", [0.6, -1.2, 0.4], degrees=True).as_matrix()
T_S = np.array([-0.062, 0.004, 0.002])
SPHERE = (np.array([0.008, -0.004, 0.05]), 0.035)


def _board_pose(
    rng: np.random.Generator, board: BoardSpec, dist: float, tilt: float = 0.7
) -> tuple[np.ndarray, np.ndarray]:
    """A random pose of a board facing the camera (board z points away from it)."""
    c = board.object_points().mean(0).astype(np.float64)
    d = np.array([rng.uniform(-tilt, tilt), rng.uniform(-tilt, tilt), -1.0])
    d *= dist * rng.uniform(0.9, 1.15) / np.linalg.norm(d)
    R, _ = look_at(c + d, c, up=(0, -1, 0))
    R = Rotation.from_euler("z", rng.uniform(-15, 15), degrees=True).as_matrix() @ R
    t = -R @ (c + d) + np.array([rng.uniform(-0.06, 0.06), rng.uniform(-0.04, 0.04), 0])
    return R, t


def _finish(
    img: np.ndarray, rng: np.random.Generator, sigma: float, blur: float = 0.7
) -> np.ndarray:
    return cv2.GaussianBlur(img, (0, 0), blur) + rng.normal(0, sigma, img.shape)


def _save(path: Path, img: np.ndarray, tiff: bool, mosaic: bool = False) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if mosaic:  # unpolarized light on a polarization sensor: one value per super-pixel
        from tpmvs.polarimetry import mosaic as to_mosaic

        img = to_mosaic(np.repeat(np.clip(img, 0, 255).round()[..., None], 4, axis=-1))
    if tiff:
        import tifffile

        tifffile.imwrite(path, np.clip(img, 0, 65535).round().astype(np.uint16))
    else:
        cv2.imwrite(str(path), np.clip(img, 0, 255).round().astype(np.uint8))


def _thermal_board(
    grid: SampleGrid, tex: Any, R: np.ndarray, t: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """Raw counts of the heated pegboard: hot holes (2000 counts above the plate)."""
    img = render_texture(grid, tex[0], tex[1], PPM, R, t, outside=1.0)
    return _finish(7200.0 + 2000.0 * (1.0 - img), rng, 12.0)


def _partial_polarizer(stokes: np.ndarray, alpha: float, er: float) -> np.ndarray:
    """Intensity behind a polarizer of extinction ratio ``er`` (Tmax = 1, Tmin = 1/er)."""
    k1, k2 = 1.0, 1.0 / er
    s0, s1, s2 = np.moveaxis(stokes, -1, 0)
    return 0.5 * ((k1 + k2) * s0 + (k1 - k2) * (s1 * np.cos(2 * alpha) + s2 * np.sin(2 * alpha)))


def make_synthetic_capture(
    root: str | Path,
    n_views: int = 6,
    n_calib: int = 6,
    n_frames: int = 3,
    seed: int = 0,
    visible_kind: str = "intensity",
    eta: float | None = None,
) -> dict[str, Any]:
    """Write a synthetic capture folder and return its ground truth.

    Args:
        root: folder to create (must not hold a ``capture.json`` yet).
        n_views: turntable views, ``360/n_views`` degrees apart.
        n_calib: board images per camera and stereo pairs.
        n_frames: raw frames per polarizer angle.
        seed: random seed (poses, noise, fixed-pattern offsets).
        visible_kind: ``"intensity"`` (grey camera, ``markers.png`` per view) or
            ``"mosaic"`` (an IMX250MZR-type camera: raw 1280×960 mosaics, 640×480
            after demosaicing; the marker view is its frame ``visible/000.png``).
        eta: ``None``: the sphere is the closed-form stand-in (s0 uniform to its
            edge); a refractive index: Kirchhoff emission, darker towards the limb
            (:func:`~tpmvs.capture.synth_render.render_sphere_stokes`).

    Returns:
        ``K_thermal``, ``dist_thermal``, ``K_visible``, ``dist_visible``, ``R_s``,
        ``t_s``, per-view world-to-camera ``R_visible``/``t_visible``,
        ``R_thermal``/``t_thermal``, board-to-visible ``board_R``/``board_t``,
        ``turntable_deg``, ``sphere_center``, ``sphere_radius``, ``extinction_ratio``,
        the true per-view thermal Stokes (counts) ``stokes_thermal`` and each raw
        pixel's coverage by the sphere ``cover_thermal``.
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    mos = visible_kind == "mosaic"
    gt, gv = SampleGrid(K_T, D_T, 320, 256), SampleGrid(K_V, D_V, 640, 480)
    ttex, vtex = board_texture(THERMAL_BOARD, PPM, 0.02), board_texture(VISIBLE_BOARD, PPM, 0.02)
    for k in range(n_calib):
        R, t = _board_pose(rng, THERMAL_BOARD, 0.62)
        _save(root / f"calibration/thermal/{k:03d}.tiff", _thermal_board(gt, ttex, R, t, rng), True)
        R, t = _board_pose(rng, VISIBLE_BOARD, 0.6)
        img = 30 + 190 * render_texture(gv, vtex[0], vtex[1], PPM, R, t, outside=0.6)
        _save(root / f"calibration/visible/{k:03d}.png", _finish(img, rng, 2.0), False, mos)
        R, t = _board_pose(rng, THERMAL_BOARD, 0.62, tilt=0.35)  # both cameras see it whole
        img = 20 + 200 * render_texture(gv, ttex[0], ttex[1], PPM, R, t, outside=0.3)  # holes dark
        _save(root / f"calibration/stereo/{k:03d}_visible.png", _finish(img, rng, 2.0), False, mos)
        img = _thermal_board(gt, ttex, R_S @ R, R_S @ t + T_S, rng)
        _save(root / f"calibration/stereo/{k:03d}_thermal.tiff", img, True)

    # Turntable: world z up through the axis; the board lies face up on it, its
    # centre a few mm off the axis and its normal 0.4 deg off the axis.
    mtex = marker_texture(MARKERS, PPM)
    c_b = np.array([*MARKERS.size_m, 0.0]) / 2
    R_wb = Rotation.from_euler("x", 0.4, degrees=True).as_matrix() @ np.diag([1.0, -1.0, -1.0])
    o_b = -R_wb @ c_b + np.array([0.003, -0.002, 0.0])
    eye = 0.4 * np.array([0.0, -np.cos(np.deg2rad(40)), np.sin(np.deg2rad(40))])
    R0, t0 = look_at(eye, (0.0, 0.0, 0.03), up=(0, 0, 1))
    er, offset = 30.0, 7000.0 + 25.0 * rng.standard_normal((256, 320))
    gain = 1.0 + 0.02 * rng.standard_normal((256, 320))
    for k in range(n_frames):
        _save(root / f"shutter/thermal_{k:03d}.tiff", offset + rng.normal(0, 6, offset.shape), True)
        _save(
            root / f"flat/thermal_{k:03d}.tiff",
            offset + gain * 2500.0 + rng.normal(0, 6, offset.shape),
            True,
        )
    truth: dict[str, list] = {n: [] for n in ("R_visible", "t_visible", "R_thermal", "t_thermal")}
    truth |= {"board_R": [], "board_t": [], "stokes_thermal": [], "cover_thermal": []}
    angles = [0, 45, 90, 135]
    for i in range(n_views):
        Ri = R0 @ Rotation.from_euler("z", 360.0 * i / n_views, degrees=True).as_matrix()
        Rt, tt = R_S @ Ri, R_S @ t0 + T_S
        truth["R_visible"].append(Ri), truth["t_visible"].append(t0)
        truth["R_thermal"].append(Rt), truth["t_thermal"].append(tt)
        truth["board_R"].append(Ri @ R_wb), truth["board_t"].append(Ri @ o_b + t0)
        img = render_texture(gv, mtex[0], mtex[1], PPM, Ri @ R_wb, Ri @ o_b + t0, outside=0.45)
        name = "visible/000.png" if mos else "markers.png"
        _save(root / f"views/{i:03d}/{name}", _finish(25 + 210 * img, rng, 2.0), False, mos)
        stokes, cover = render_sphere_stokes(
            gt, Rt, tt, SPHERE[0], SPHERE[1], 3000.0, 400.0, eta=eta
        )
        truth["stokes_thermal"].append(stokes)
        truth["cover_thermal"].append(cover)
        for a in angles:
            # optics blur the scene; offset and gain are the sensor's, per pixel
            optical = cv2.GaussianBlur(_partial_polarizer(stokes, np.deg2rad(a), er), (0, 0), 0.5)
            clean = offset + gain * optical
            for k in range(n_frames):
                _save(
                    root / f"views/{i:03d}/thermal/{a:03d}_{k}.tiff",
                    clean + rng.normal(0, 8.0, clean.shape),
                    True,
                )
    meta = {
        "format": "tpmvs-capture/1",
        "units": "m",
        "views": n_views,
        "thermal": {
            "kind": "angles",
            "polarizer_angles_deg": angles,
            "extinction_ratio": er,
            "image_units": "counts",
            "calibration_board": THERMAL_BOARD.to_dict(),
        },
        "visible": {"kind": visible_kind, "calibration_board": VISIBLE_BOARD.to_dict(), "bits": 8},
        "stereo_board": THERMAL_BOARD.to_dict(),
        "markers": MARKERS.__dict__,
        "poses": "aruco",
    }
    if eta is None:
        # the stand-in sphere's s0 is uniform out to its edge (no Fresnel limb), so a
        # pixel's contrast is its coverage, and half-covered pixels read 0.5
        meta["thermal"]["mask_level"] = 0.5
    (root / "capture.json").write_text(json.dumps(meta, indent=2))
    out = {k: np.asarray(v) for k, v in truth.items()}
    out |= {
        "K_thermal": K_T,
        "dist_thermal": D_T,
        "K_visible": K_V,
        "dist_visible": D_V,
        "R_s": R_S,
        "t_s": T_S,
    }
    out |= {"turntable_deg": 360.0 * np.arange(n_views) / n_views, "extinction_ratio": er}
    out |= {"sphere_center": SPHERE[0], "sphere_radius": SPHERE[1]}
    small = {
        k: v.tolist() if isinstance(v, np.ndarray) else v
        for k, v in out.items()
        if k not in ("stokes_thermal", "cover_thermal")
    }
    (root / "truth.json").write_text(json.dumps(small, indent=1))
    return out


def cached_synthetic_capture(cache_dir: str | Path, **kwargs: Any) -> tuple[Path, dict[str, Any]]:
    """The capture of ``make_synthetic_capture(**kwargs)`` under ``cache_dir``, made
    once: the sub-folder is keyed on the generator's source and arguments, so a
    changed generator never serves a stale capture.

    Returns:
        The capture folder (treat as read-only; copy it to alter it) and the truth.
    """
    import hashlib
    import inspect

    from tpmvs.capture import synth_render

    src = inspect.getsource(sys.modules[__name__]) + inspect.getsource(synth_render)
    key = hashlib.sha1((src + repr(sorted(kwargs.items()))).encode()).hexdigest()[:12]
    root = Path(cache_dir) / f"synthetic-{key}"
    done = root / "truth.npz"
    if not done.is_file():
        tmp = Path(cache_dir) / f".synthetic-{key}-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        truth = make_synthetic_capture(tmp / "capture", **kwargs)
        np.savez(tmp / "truth.npz", **{k: np.asarray(v) for k, v in truth.items()})
        try:  # another process may have finished the same capture meanwhile
            if not done.is_file():
                shutil.rmtree(root, ignore_errors=True)
                os.replace(tmp, root)
        except OSError:
            pass
        shutil.rmtree(tmp, ignore_errors=True)
    with np.load(done, allow_pickle=False) as z:
        truth = {k: z[k] for k in z.files}
    return root / "capture", truth


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python -m tpmvs.capture.synthetic OUT")
    make_synthetic_capture(sys.argv[1])
    print(f"wrote a synthetic capture to {sys.argv[1]}")
