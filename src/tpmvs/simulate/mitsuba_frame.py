"""Mitsuba 3 glue for the visible renderer: the camera and Stokes-frame conventions
(the two places where Mitsuba and SPEC §1 disagree), and the scene (materials, lights).

**Camera.** A Mitsuba ``perspective`` sensor looks along its local +z with +y up
and +x to the *left*; an OpenCV camera (SPEC §1) looks along +z with +x right and
+y down. So the sensor's ``to_world`` is ``[Rᵀ diag(-1, -1, 1) | C]`` with
``C = -Rᵀ t`` the camera centre. Mitsuba's film coordinate of a pixel runs over
``[0, W) × [0, H)`` with the centre of pixel ``(u, v)`` at ``(u + ½, v + ½)``; the
SPEC puts it at ``(u, v)``. The principal point ``(cx, cy)`` therefore sits at
film fraction ``((cx + ½)/W, (cy + ½)/H)``, and Mitsuba's
``principal_point_offset_{x,y}`` (fractions of the film, positive moving the
principal point towards -u / -v) are ``½ - (cx + ½)/W`` and ``½ - (cy + ½)/H``.
The horizontal field of view is ``2 atan(W / (2 fx))``; Mitsuba has square
pixels only, so ``fx`` must equal ``fy`` and the skew must be zero.

**Stokes frame.** Mitsuba's ``stokes`` integrator writes, for a camera ray of
direction ``d``, the Stokes vector of the light travelling along ``w = -d`` in
the right-handed basis ``(x_m, y_m, w)``, where ``x_m = normalize(d × up)``,
``up`` is the sensor's local +y (image up) in the world, and ``y_m = w × x_m``
(the receiver's view, SPIE convention). The integrator takes ``up`` from the
scene's *first* sensor whatever sensor renders, so every scene built here holds
exactly one sensor. On the optical axis ``x_m`` is the image +u axis and ``y_m``
the image -v axis: Mitsuba measures angles from +u towards up, SPEC §1 towards down.

The SPEC frame used here, for every pixel, is ``x_s = normalize(e_u - (e_u·d) d)``
(the camera x axis projected onto the plane perpendicular to the ray) and
``y_s = d × x_s`` (close to +v). With ``δ`` the angle of ``x_m`` in ``(x_s, y_s)``
the polarisation angle maps as ``α_spec = δ - α_mitsuba``, i.e.

    s1' = s1 cos 2δ + s2 sin 2δ,    s2' = s1 sin 2δ - s2 cos 2δ.

On the optical axis ``δ = 0`` and this is the plain flip ``s2' = -s2``; off axis
``δ`` grows as the product of the ray's horizontal and vertical slopes (1.3° at
the corners of the default 612 × 512 visible camera, 12° at the corners of a 67°
field of view), which is why it is applied per pixel.

What the renderer gives is physics, not the MVAS rule: diffuse light leaves
polarised in the plane of the normal and the ray, so its AoLP equals the SPEC's
``φ = atan2(n_y, n_x)`` exactly on the optical axis and up to perspective terms
of first order in the ray's angle to the axis elsewhere (a degree or so for an
object in the middle of the default visible camera).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import trimesh

from tpmvs.errors import InputError, TpmvsError
from tpmvs.geometry import Camera, pixel_grid

#: Variants tried in order; the polarised spectral one is the physically faithful one.
POLARIZED_VARIANTS = ("scalar_spectral_polarized", "scalar_rgb_polarized", "scalar_mono_polarized")

_FLIP_XY = np.diag([-1.0, -1.0, 1.0])


def require_mitsuba(variant: str | None = None) -> Any:
    """Import Mitsuba 3 and select a polarised variant.

    Args:
        variant: a Mitsuba variant name, or None for the first available of
            :data:`POLARIZED_VARIANTS`.

    Returns:
        the ``mitsuba`` module, with the variant set.

    Raises:
        TpmvsError: if Mitsuba is not installed or has no polarised scalar variant.
    """
    try:
        import mitsuba as mi
    except ImportError as exc:
        raise TpmvsError(
            "visible rendering needs Mitsuba 3: pip install mitsuba (or pip install tpmvs[visible])"
        ) from exc
    available = mi.variants()
    wanted = [variant] if variant is not None else list(POLARIZED_VARIANTS)
    for name in wanted:
        if name in available:
            if mi.variant() != name:
                mi.set_variant(name)
            return mi
    raise TpmvsError(
        f"Mitsuba {mi.__version__} has none of the variants {wanted} (it has {available}); "
        "install the wheel from PyPI: pip install mitsuba"
    )


def check_square_pixels(camera: Camera, name: str = "cameras") -> None:
    """Raise :class:`InputError` unless ``camera.K`` has ``fx == fy`` and no skew."""
    K = np.asarray(camera.K, dtype=np.float64)
    fx, fy, skew = K[0, 0], K[1, 1], K[0, 1]
    if abs(fx - fy) > 1e-6 * fx or abs(skew) > 1e-9 * fx or K[1, 0] or K[2, 0] or K[2, 1]:
        raise InputError(
            name, f"Mitsuba renders square pixels only: need fx == fy and zero skew, got K = {K}"
        )


def sensor_to_world(camera: Camera) -> np.ndarray:
    """``(4, 4)`` Mitsuba ``to_world`` of the sensor that sees what ``camera`` sees."""
    M = np.eye(4)
    M[:3, :3] = np.asarray(camera.R, dtype=np.float64).T @ _FLIP_XY
    M[:3, 3] = camera.center
    return M


def sensor_dict(
    camera: Camera, spp: int, seed: int = 0, crop: tuple[int, int, int, int] | None = None
) -> dict:
    """Mitsuba ``perspective`` sensor (box pixel filter, independent sampler) for ``camera``.

    Args:
        camera: an OpenCV :class:`~tpmvs.geometry.Camera` with square pixels.
        spp: samples per pixel.
        seed: the sampler's seed.
        crop: ``(u0, v0, width, height)`` window of pixels to render, or None for all.
    """
    mi = require_mitsuba()
    check_square_pixels(camera)
    W, H = int(camera.width), int(camera.height)
    fx, cx, cy = camera.K[0, 0], camera.K[0, 2], camera.K[1, 2]
    d = {
        "type": "perspective",
        "fov_axis": "x",
        "fov": float(np.degrees(2.0 * np.arctan(W / (2.0 * fx)))),
        "principal_point_offset_x": float(0.5 - (cx + 0.5) / W),
        "principal_point_offset_y": float(0.5 - (cy + 0.5) / H),
        "near_clip": 1e-4,
        "far_clip": 1e5,
        "to_world": mi.ScalarTransform4f(sensor_to_world(camera).tolist()),
        "film": {
            "type": "hdrfilm",
            "width": W,
            "height": H,
            "rfilter": {"type": "box"},
            "pixel_format": "rgb",
            "sample_border": False,
        },
        "sampler": {"type": "independent", "sample_count": int(spp), "seed": int(seed)},
    }
    if crop is not None:
        u0, v0, w, h = (int(x) for x in crop)
        if u0 < 0 or v0 < 0 or w < 1 or h < 1 or u0 + w > W or v0 + h > H:
            raise InputError("crop", f"window {crop} does not fit in a {W} x {H} image")
        d["film"] |= {"crop_offset_x": u0, "crop_offset_y": v0, "crop_width": w, "crop_height": h}
    return d


def camera_ray_dirs(camera: Camera) -> np.ndarray:
    """``(H, W, 3)`` unit ray directions through the pixel centres, camera frame."""
    uv = pixel_grid(camera.width, camera.height)
    h = np.concatenate([uv, np.ones_like(uv[..., :1])], axis=-1)
    d = h @ np.linalg.inv(camera.K).T
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def mitsuba_to_spec_stokes(stokes_mi: np.ndarray, camera: Camera) -> np.ndarray:
    """Re-express Mitsuba ``stokes`` output in the SPEC §1 image frame (module docstring).

    Args:
        stokes_mi: ``(H, W, 3)`` ``(s0, s1, s2)`` as written by Mitsuba's ``stokes``
            integrator for a scene whose only sensor is ``camera``.
        camera: the view that rendered it.

    Returns:
        ``(H, W, 3)`` float32 ``(s0, s1, s2)``: AoLP from +u towards +v.
    """
    s = np.asarray(stokes_mi, dtype=np.float64)
    if s.shape != (camera.height, camera.width, 3):
        raise InputError(
            "stokes_mi", f"expected shape {(camera.height, camera.width, 3)}, got {s.shape}"
        )
    d = camera_ray_dirs(camera)
    up = np.array([0.0, -1.0, 0.0])  # the sensor's local +y, in the OpenCV camera frame
    x_m = np.cross(d, up)
    x_m /= np.linalg.norm(x_m, axis=-1, keepdims=True)
    x_s = np.array([1.0, 0.0, 0.0]) - d[..., :1] * d
    x_s /= np.linalg.norm(x_s, axis=-1, keepdims=True)
    y_s = np.cross(d, x_s)
    two_delta = 2.0 * np.arctan2((x_m * y_s).sum(-1), (x_m * x_s).sum(-1))
    c, sn = np.cos(two_delta), np.sin(two_delta)
    s1, s2 = s[..., 1], s[..., 2]
    out = np.stack([s[..., 0], s1 * c + s2 * sn, s1 * sn - s2 * c], axis=-1)
    return out.astype(np.float32)


#: Mitsuba BSDFs. ``pplastic`` (Baek et al. 2018) polarises its diffuse lobe by the
#: refraction out of the surface, as real dielectrics do; Mitsuba's ``roughplastic``
#: would depolarise it and lose the AoLP = φ signal of the MVAS baseline.
MATERIALS: dict[str, dict] = {
    "plastic": {
        "type": "pplastic",
        "diffuse_reflectance": {"type": "rgb", "value": [0.35, 0.35, 0.35]},
        "alpha": 0.15,
        "distribution": "ggx",
        "int_ior": 1.5,
    },
    "ceramic": {
        "type": "pplastic",
        "diffuse_reflectance": {"type": "rgb", "value": [0.8, 0.8, 0.8]},
        "alpha": 0.04,
        "distribution": "ggx",
        "int_ior": 1.5,
    },
    "black_plastic": {  # low albedo: specular (AoLP = φ + π/2) dominates, as in the paper
        "type": "pplastic",
        "diffuse_reflectance": {"type": "rgb", "value": [0.03, 0.03, 0.03]},
        "alpha": 0.1,
        "distribution": "ggx",
        "int_ior": 1.5,
    },
    "glass": {"type": "dielectric", "int_ior": 1.5, "ext_ior": 1.0},
    "conductor": {"type": "roughconductor", "material": "Al", "alpha": 0.1, "distribution": "ggx"},
}

ENVS = ("window", "constant", "gradient")

_AMBIENT = {"window": 0.15, "constant": 1.0}
_WINDOW_RADIANCE = 12.0  # the window's radiance relative to a white ambient of 1


def _rgb(value: float) -> dict:
    return {"type": "rgb", "value": [float(value)] * 3}


def mitsuba_mesh(mesh: trimesh.Trimesh, bsdf: dict) -> Any:
    """A Mitsuba ``Mesh`` of ``mesh`` with its smooth (area-weighted) vertex normals."""
    mi = require_mitsuba()
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf)
    m = mi.Mesh("object", len(mesh.vertices), len(mesh.faces), props, has_vertex_normals=True)
    params = mi.traverse(m)
    params["vertex_positions"] = np.asarray(mesh.vertices, dtype=np.float32).ravel()
    params["faces"] = np.asarray(mesh.faces, dtype=np.uint32).ravel()
    params["vertex_normals"] = np.asarray(mesh.vertex_normals, dtype=np.float32).ravel()
    params.update()
    return m


def _gradient_envmap(mi: Any) -> dict:
    """Sky from 1.0 at the zenith to 0.05 below the horizon, world +z up."""
    elevation = np.linspace(np.pi / 2, -np.pi / 2, 64)
    value = 0.05 + 0.95 * np.clip(np.sin(elevation), 0.0, None)
    img = np.repeat(np.repeat(value[:, None, None], 128, axis=1), 3, axis=2).astype(np.float32)
    # Mitsuba's envmap has +y up; rotate it to world +z.
    to_world = mi.ScalarTransform4f().rotate([1.0, 0.0, 0.0], 90.0)
    return {"type": "envmap", "bitmap": mi.Bitmap(img), "to_world": to_world}


def scene_dict(
    mesh: trimesh.Trimesh, material: str, env: str, floor: bool, light_dir: Any, max_depth: int
) -> dict:
    """Mitsuba scene (without sensor): object, lights, optional floor, Stokes integrator.

    The lights are fixed in the world and sized from the object's bounding sphere
    (centre ``c``, radius ``r``): the window is a square of side ``2r`` at
    ``c + 4r · light_dir`` facing ``c``.
    """
    mi = require_mitsuba()
    ldir = np.asarray(light_dir, dtype=np.float64).reshape(-1)
    if ldir.shape != (3,) or not np.all(np.isfinite(ldir)) or np.linalg.norm(ldir) == 0:
        raise InputError("light_dir", f"must be a finite non-zero (3,) vector, got {light_dir}")
    ldir = ldir / np.linalg.norm(ldir)
    lo, hi = mesh.bounds
    c = 0.5 * (lo + hi)
    r = float(np.linalg.norm(hi - lo) / 2)
    up = [0.0, 0.0, 1.0] if abs(ldir[2]) < 0.99 else [0.0, 1.0, 0.0]
    d = {
        "type": "scene",
        "integrator": {"type": "stokes", "nested": {"type": "path", "max_depth": int(max_depth)}},
        "object": mitsuba_mesh(mesh, MATERIALS[material]),
    }
    if env == "gradient":
        d["sky"] = _gradient_envmap(mi)
    else:
        d["ambient"] = {"type": "constant", "radiance": _rgb(_AMBIENT[env])}
    if env != "constant":
        d["window"] = {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f()
            .look_at(origin=(c + 4 * r * ldir).tolist(), target=c.tolist(), up=up)
            .scale([r, r, 1.0]),
            "emitter": {"type": "area", "radiance": _rgb(_WINDOW_RADIANCE)},
        }
    if floor:
        checker = {
            "type": "checkerboard",
            "color0": _rgb(0.1),
            "color1": _rgb(0.7),
            "to_uv": mi.ScalarTransform4f().scale([6.0, 6.0, 1.0]),
        }
        d["floor"] = {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f().translate([c[0], c[1], lo[2]]).scale([6 * r] * 3),
            "bsdf": {"type": "diffuse", "reflectance": checker},
        }
    return d
