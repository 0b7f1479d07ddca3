"""Visible-light polarisation images for the MVAS baseline, rendered with Mitsuba 3.

The visible camera (a FLIR Blackfly S BFS-U3-51S5P-like polarisation camera) sits
on the thermal camera's rig, offset by a stereo extrinsic. The images come from
Mitsuba's polarised path tracer (``scalar_spectral_polarized``) with physically
based materials under a world-fixed light, so the mixing of diffuse (AoLP = φ)
and specular (AoLP = φ + π/2) polarisation, and the background seen through
glass, are the renderer's, not rules. Stokes vectors are converted to the SPEC
§1 frame by :func:`tpmvs.simulate.mitsuba_frame.mitsuba_to_spec_stokes`.

Mitsuba is optional: it is imported on use, with a message naming the package.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import trimesh
from tqdm.auto import tqdm

from tpmvs.errors import InputError
from tpmvs.geometry import Camera, pixel_grid, pixel_rays
from tpmvs.simulate import mitsuba_frame as mf

#: Blackfly S BFS-U3-51S5P: Sony IMX250MZR, 2448 × 2048 pixels of 3.45 µm, binned
#: 4 × 4 to 612 × 512 pixels of 13.8 µm; with a 25 mm lens f = 25 mm / 13.8 µm.
VISIBLE_WIDTH, VISIBLE_HEIGHT = 612, 512
VISIBLE_PIXEL_PITCH_M = 4 * 3.45e-6
VISIBLE_FOCAL_M = 25e-3
VISIBLE_F_PX = VISIBLE_FOCAL_M / VISIBLE_PIXEL_PITCH_M  # ≈ 1811.6 px, 19.2° horizontal FOV

#: Default rig: axes parallel, visible camera 5 cm to the right (+x) of the thermal one.
DEFAULT_STEREO_R = np.eye(3)
DEFAULT_STEREO_T = np.array([-0.05, 0.0, 0.0])  # x_vis = x_th + t: centre at x_th = +0.05 m

#: Polarizer angles of the IMX250MZR, radians.
ANGLES_RAD = np.deg2rad([0.0, 45.0, 90.0, 135.0])

# Linear-sRGB luminance: the BFS-U3-51S5P is monochrome.
_LUMA = np.array([0.2126, 0.7152, 0.0722])


def visible_cameras(
    thermal_cameras: list[Camera],
    stereo_R: Any = None,
    stereo_t: Any = None,
    width: int = VISIBLE_WIDTH,
    height: int = VISIBLE_HEIGHT,
    f_px: float = VISIBLE_F_PX,
) -> list[Camera]:
    """The visible camera of each view, rigidly attached to the thermal one.

    Args:
        thermal_cameras: the thermal views.
        stereo_R: ``(3, 3)`` rotation of the stereo extrinsic, ``x_vis = R_s x_th + t_s``
            (camera frames, SPEC §1); None for identity.
        stereo_t: ``(3,)`` translation in scene units; None for :data:`DEFAULT_STEREO_T`
            (a 5 cm baseline; pass your own if the scene is not in metres).
        width, height: visible image size in pixels (default: binned BFS-U3-51S5P).
        f_px: focal length in pixels (default: 25 mm lens on 13.8 µm pixels);
            the principal point is the image centre ``((W-1)/2, (H-1)/2)``.

    Returns:
        one :class:`Camera` per view with ``R = R_s R_th`` and ``t = R_s t_th + t_s``.
    """
    R_s = np.asarray(DEFAULT_STEREO_R if stereo_R is None else stereo_R, dtype=np.float64)
    t_s = np.asarray(DEFAULT_STEREO_T if stereo_t is None else stereo_t, dtype=np.float64)
    if R_s.shape != (3, 3) or not np.allclose(R_s @ R_s.T, np.eye(3), atol=1e-6):
        raise InputError("stereo_R", f"must be a (3, 3) rotation matrix, got {R_s.tolist()}")
    if np.linalg.det(R_s) < 0:
        raise InputError("stereo_R", "has determinant -1: a reflection, not a rotation")
    if t_s.shape != (3,) or not np.all(np.isfinite(t_s)):
        raise InputError("stereo_t", f"must be a finite (3,) vector, got {t_s.tolist()}")
    if not (np.isfinite(f_px) and f_px > 0):
        raise InputError("f_px", f"must be a positive focal length in pixels, got {f_px}")
    if int(width) < 1 or int(height) < 1:
        raise InputError("width/height", f"must be positive, got {width} x {height}")
    if len(thermal_cameras) == 0:
        raise InputError("thermal_cameras", "is empty")
    K = np.array([[f_px, 0.0, (width - 1) / 2.0], [0.0, f_px, (height - 1) / 2.0], [0, 0, 1.0]])
    return [
        Camera(K=K, R=R_s @ c.R, t=R_s @ c.t + t_s, width=int(width), height=int(height))
        for c in thermal_cameras
    ]


def object_masks(mesh: trimesh.Trimesh, cameras: list[Camera]) -> np.ndarray:
    """``(N, H, W)`` bool: the ray through each pixel centre hits ``mesh`` (embree)."""
    masks = []
    for cam in cameras:
        uv = pixel_grid(cam.width, cam.height).reshape(-1, 2)
        o, d = pixel_rays(uv, cam.K, cam.R, cam.t)
        hit = mesh.ray.intersects_any(np.broadcast_to(o, d.shape), d)
        masks.append(hit.reshape(cam.height, cam.width))
    return np.stack(masks)


def _check_inputs(mesh: Any, cameras: Any, spp: int) -> None:
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError("mesh", "must be a non-empty trimesh.Trimesh")
    if not np.all(np.isfinite(mesh.vertices)):
        raise InputError("mesh", "has non-finite vertices")
    if len(cameras) == 0 or not all(isinstance(c, Camera) for c in cameras):
        raise InputError("cameras", "must be a non-empty list of tpmvs.geometry.Camera")
    if len({(c.width, c.height) for c in cameras}) != 1:
        raise InputError("cameras", "must all have the same image size")
    for c in cameras:
        mf.check_square_pixels(c)
    if int(spp) != spp or spp < 1:
        raise InputError("spp", f"must be a positive integer, got {spp}")


def render_visible(
    mesh: trimesh.Trimesh,
    cameras: list[Camera],
    material: str = "plastic",
    *,
    spp: int = 16,
    env: str = "window",
    floor: bool | None = None,
    light_dir: Any = (0.5, -0.5, 0.7),
    max_depth: int | None = None,
    background_spp: int | None = None,
    exposure: float | None = None,
    seed: int = 0,
    progress: bool = True,
) -> dict[str, np.ndarray]:
    """Render polarisation images of ``mesh`` with Mitsuba 3's polarised path tracer.

    Args:
        mesh: the object in world units (scene units), rendered with smooth normals.
        cameras: the views (OpenCV, SPEC §1), square pixels, one image size.
        material: one of :data:`~tpmvs.simulate.mitsuba_frame.MATERIALS`:
            ``"plastic"`` (rough polarised plastic, Baek et al.), ``"ceramic"``
            (glossy white), ``"glass"`` (smooth dielectric, η = 1.5) or
            ``"conductor"`` (rough aluminium).
        spp: samples per pixel (noise in AoLP falls as ``1/sqrt(spp)``).
        env: ``"window"`` (dim uniform ambient plus a bright rectangular window
            towards ``light_dir``), ``"constant"`` (uniform white) or ``"gradient"``
            (sky brighter towards world +z, plus the window).
        floor: put a checkerboard floor under the object (world +z up); None: only
            for ``"glass"``, so that the background shows through it.
        light_dir: world direction from the object towards the window.
        max_depth: path length; None for 8 (glass) or 5.
        background_spp: samples per pixel of the pixels more than 4 pixels away from
            the object's bounding box (the object window gets ``spp``); None for
            ``max(1, spp // 8)``; ``spp`` renders every pixel alike.
        exposure: gain applied to ``images`` and ``stokes`` (radiance relative to a
            white sky of 1); None picks one gain for all views that puts the 99th
            percentile of the object's pixels at 0.9 (16-bit PNG full scale is 1).
        seed: base seed; view ``i`` uses ``seed + i``.
        progress: show a progress bar over the views.

    Returns:
        dict with ``images`` ``(N, H, W, 4)`` float32 intensities behind ideal
        polarizers at 0/45/90/135° (linear luminance times ``exposure``),
        ``stokes`` ``(N, H, W, 3)`` float32 SPEC-frame ``(s0, s1, s2)`` (same
        scale), ``masks`` ``(N, H, W)`` bool (object hit at the pixel centre),
        ``angles_rad`` ``(4,)`` and ``exposure`` (the gain used, float).

    Raises:
        InputError: on a bad argument. TpmvsError: if Mitsuba is missing.
    """
    _check_inputs(mesh, cameras, spp)
    if material not in mf.MATERIALS:
        raise InputError("material", f"must be one of {sorted(mf.MATERIALS)}, got {material!r}")
    if env not in mf.ENVS:
        raise InputError("env", f"must be one of {sorted(mf.ENVS)}, got {env!r}")
    mi = mf.require_mitsuba()
    from tpmvs.polarimetry import polarizer_images_from_stokes

    floor = material == "glass" if floor is None else bool(floor)
    depth = (8 if material == "glass" else 5) if max_depth is None else int(max_depth)
    bg_spp = max(1, spp // 8) if background_spp is None else int(background_spp)
    if not 1 <= bg_spp <= spp:
        raise InputError("background_spp", f"must be in [1, spp={spp}], got {background_spp}")
    base = mf.scene_dict(mesh, material, env, floor, light_dir, depth)
    masks = object_masks(mesh, cameras)
    stokes = []
    for i, cam in enumerate(tqdm(cameras, desc="visible views", disable=not progress)):
        box = _object_window(masks[i], margin=4)
        if bg_spp == spp or box is None:
            s = _render_stokes(mi, base, cam, spp, seed + i, None)
        else:
            s = _render_stokes(mi, base, cam, bg_spp, seed + i, None)
            u0, v0, w, h = box
            s[v0 : v0 + h, u0 : u0 + w] = _render_stokes(mi, base, cam, spp, seed + i, box)
        stokes.append(mf.mitsuba_to_spec_stokes(s, cam))
    stokes = np.stack(stokes)
    images = polarizer_images_from_stokes(stokes, ANGLES_RAD)
    gain = _auto_exposure(images, masks) if exposure is None else float(exposure)
    if not (np.isfinite(gain) and gain > 0):
        raise InputError("exposure", f"must be a positive gain, got {exposure}")
    return {
        "images": (gain * images).astype(np.float32),
        "stokes": (gain * stokes).astype(np.float32),
        "masks": masks,
        "angles_rad": ANGLES_RAD.copy(),
        "exposure": gain,
    }


def _auto_exposure(images: np.ndarray, masks: np.ndarray, level: float = 0.9) -> float:
    """One gain for all views that puts the 99th percentile of the object's brightest
    polarizer image at ``level``, as a camera set not to saturate the object would."""
    on = images.max(-1)[masks]
    ref = float(np.percentile(on, 99.0)) if on.size else float(images.max())
    return level / ref if ref > 0 else 1.0


def _object_window(mask: np.ndarray, margin: int) -> tuple[int, int, int, int] | None:
    """``(u0, v0, width, height)`` of the mask's bounding box grown by ``margin`` pixels."""
    rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
    if len(rows) == 0:
        return None
    H, W = mask.shape
    v0, v1 = max(rows[0] - margin, 0), min(rows[-1] + margin + 1, H)
    u0, u1 = max(cols[0] - margin, 0), min(cols[-1] + margin + 1, W)
    return int(u0), int(v0), int(u1 - u0), int(v1 - v0)


def _render_stokes(mi: Any, base: dict, cam: Camera, spp: int, seed: int, crop: Any) -> np.ndarray:
    """Mitsuba-frame ``(h, w, 3)`` luminance Stokes of one view (or of its ``crop``)."""
    scene = mi.load_dict({**base, "sensor": mf.sensor_dict(cam, spp, seed, crop)})
    mi.render(scene, spp=int(spp), seed=int(seed))
    layers = dict(scene.sensors()[0].film().bitmap().split())
    return np.stack([np.asarray(layers[f"S{k}"], dtype=np.float64) @ _LUMA for k in range(3)], -1)
