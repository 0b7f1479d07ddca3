"""A whole simulated capture: turntable cameras, thermal (and visible) views, ground
truth, written as a ``tpmvs-scene/1`` folder through :func:`tpmvs.data.write_scene`.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import trimesh
from tqdm import tqdm

from tpmvs import physics, polarimetry
from tpmvs.data import write_scene
from tpmvs.data.types import GroundTruth, Modality, Scene
from tpmvs.errors import InputError
from tpmvs.geometry import (
    Camera,
    bounding_sphere_scale_mat,
    pixel_grid,
    pixel_rays,
    turntable_cameras,
)
from tpmvs.simulate.config import HotSource, SimConfig
from tpmvs.simulate.mosaic import mosaic_meta, output_angles_rad, output_camera, render_mosaic_view
from tpmvs.simulate.objects import part_ids
from tpmvs.simulate.raycast import MeshCaster
from tpmvs.simulate.temperature import surface_temperature
from tpmvs.simulate.thermal import noise_sigma, render_thermal_view

COUNTS_BITS = 14


def auto_distance(mesh: trimesh.Trimesh, config: SimConfig) -> float:
    """Camera distance (metres) at which the object's bounding sphere spans ``config.fill``
    of the shorter image side."""
    radius = 0.5 * float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))
    side = min(config.sensor.width, config.sensor.height)
    # the sphere's angular radius is asin(r / d); its image half-size f·tan(asin(r / d))
    half = np.arctan(0.5 * config.fill * side / config.sensor.f_px)
    return radius / np.sin(half)


def thermal_cameras(mesh: trimesh.Trimesh, config: SimConfig) -> list[Camera]:
    """The turntable of ``config.n_views`` cameras around the object's bounding-box centre."""
    d = config.distance_m if config.distance_m is not None else auto_distance(mesh, config)
    s = config.sensor
    target = 0.5 * (mesh.bounds[0] + mesh.bounds[1])
    radius = 0.5 * float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))
    if d <= radius:
        raise InputError(
            "distance_m",
            f"{d:g} m puts the camera inside the object's bounding sphere "
            f"(radius {radius:.4g} m); use a larger distance",
        )
    rings = config.elevations_deg or (config.elevation_deg,)
    cams: list[Camera] = []
    start = 0.0
    for k, elevation in enumerate(rings):  # n_views split over the rings
        n = config.n_views // len(rings) + (k < config.n_views % len(rings))
        cams += turntable_cameras(n, d, elevation, s.K, s.width, s.height, target, start_deg=start)
        start += 180.0 / n  # the next ring looks between this one's views
    return cams


def counts_encoding(config: SimConfig) -> dict:
    """``encoding`` of 14-bit counts (``radiance = gain · counts + offset``) whose range
    holds every radiance of the scene with 25% head-room."""
    temps = [config.t_object_K, config.t_env_K, *(s.t_K for s in config.hot_sources)]
    if config.temperature is not None:
        temps += list(config.temperature.extremes(config))
    top = 1.25 * float(physics.band_radiance(max(temps), *config.band_m))
    return {
        "file": "tiff",
        "dtype": "uint16",
        "gain": top / (2**COUNTS_BITS - 1),
        "offset": 0.0,
        "bits": COUNTS_BITS,
    }


def _thermal_meta(config: SimConfig) -> dict:
    lo, hi = (round(b * 1e6, 3) for b in config.band_m)
    meta = {
        "image_units": f"W m^-2 sr^-1 ({lo:g}-{hi:g} um band radiance)",
        "noise_sigma": noise_sigma(config) if config.netd_K > 0 else 0.0,
    }
    if config.extinction_ratio is not None:
        meta["polarizer_extinction_ratio"] = config.extinction_ratio
    if config.counts14:
        meta["encoding"] = counts_encoding(config)
    if config.thermal_mosaic:
        meta["mosaic"] = mosaic_meta(config)
    return meta


def _check_parts(mesh: trimesh.Trimesh, config: SimConfig) -> None:
    n_parts = int(part_ids(mesh).max()) + 1
    if len(config.etas) not in (1, n_parts):
        raise InputError("eta", f"has {len(config.etas)} values but the mesh has {n_parts} parts")
    if len(config.depolarizations) not in (1, n_parts):
        raise InputError(
            "depolarization",
            f"has {len(config.depolarizations)} values but the mesh has {n_parts} parts",
        )


def placed_sources(
    sources: tuple[HotSource, ...], cam: Camera, first: Camera, axis: np.ndarray
) -> tuple[HotSource, ...]:
    """World-frame hot sources for view ``cam``: ``with_camera`` sources turn about the
    vertical line through ``axis`` by the camera's azimuth relative to ``first``;
    ``camera_frame`` sources sit at ``center_m`` in ``cam``'s own frame."""
    a0, a = (np.arctan2(*(c.center - axis)[[1, 0]]) for c in (first, cam))
    c, s = np.cos(a - a0), np.sin(a - a0)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def place(src: HotSource) -> HotSource:
        if src.camera_frame:  # x_cam = R x_world + t
            center = cam.R.T @ (np.asarray(src.center_m, dtype=np.float64) - cam.t)
        elif src.with_camera:
            center = axis + rot @ (np.asarray(src.center_m) - axis)
        else:
            return src
        return dataclasses.replace(
            src, center_m=tuple(float(x) for x in center), with_camera=False, camera_frame=False
        )

    return tuple(place(src) for src in sources)


def render_thermal(
    mesh: trimesh.Trimesh, cameras: list[Camera], config: SimConfig, progress: bool = True
) -> dict[str, np.ndarray]:
    """Thermal views of ``mesh`` (world units) from ``cameras``.

    Returns:
        ``images`` ``(N, H, W, A)`` float32 band radiance behind the polarizer,
        ``stokes`` ``(N, H, W, 3)`` float32 noise-free image-frame Stokes,
        ``masks`` ``(N, H, W)`` bool, ``normals`` ``(N, H, W, 3)`` float32 world normals
        (NaN off the object). View ``i``'s noise comes from the seed ``(seed, i)``.
        With ``config.thermal_mosaic`` the ``cameras`` are the raw focal-plane arrays
        and the arrays are the demosaiced ones (:mod:`tpmvs.simulate.mosaic`).
    """
    _check_parts(mesh, config)
    if config.temperature is not None:  # geometry left as None comes from the mesh
        config = dataclasses.replace(config, temperature=config.temperature.for_mesh(mesh))
    caster = MeshCaster(mesh)
    axis = 0.5 * (mesh.bounds[0] + mesh.bounds[1])
    views = []
    for i, cam in enumerate(
        tqdm(cameras, desc="thermal views", unit="view", disable=not progress or None)
    ):
        rng = np.random.default_rng([config.seed, i])
        placed = placed_sources(config.hot_sources, cam, cameras[0], axis)
        view_config = dataclasses.replace(config, hot_sources=placed)
        render = render_mosaic_view if config.thermal_mosaic else render_thermal_view
        views.append(render(caster, cam, view_config, rng))
    return {
        "images": np.stack([v.images for v in views]),
        "stokes": np.stack([v.stokes for v in views]).astype(np.float32),
        "masks": np.stack([v.mask for v in views]),
        "normals": np.stack([v.normals for v in views]),
    }


def world_normals(mesh: trimesh.Trimesh, cameras: list[Camera]) -> np.ndarray:
    """``(N, H, W, 3)`` float32 smooth world normals seen by each camera, NaN off the mesh."""
    caster = MeshCaster(mesh)
    out = []
    for cam in cameras:
        o, d = pixel_rays(pixel_grid(cam.width, cam.height).reshape(-1, 2), cam.K, cam.R, cam.t)
        out.append(caster.cast(o, d).normals.reshape(cam.height, cam.width, 3))
    return np.stack(out).astype(np.float32)


def _visible_modality(mesh, cams, scale_mat, config, progress) -> Modality:
    try:
        from tpmvs.simulate import visible
    except ModuleNotFoundError as e:
        raise InputError(
            "visible", f"the visible renderer (tpmvs.simulate.visible) is not available: {e}"
        ) from e
    R_s, t_s = np.eye(3), np.array([-config.stereo_baseline_m, 0.0, 0.0])
    w, h = config.visible_size
    f_px = visible.VISIBLE_F_PX * w / visible.VISIBLE_WIDTH
    vcams = visible.visible_cameras(cams, R_s, t_s, width=w, height=h, f_px=f_px)
    out = visible.render_visible(
        mesh,
        vcams,
        material=config.material,
        spp=config.visible_spp,
        seed=config.seed,
        progress=progress,
    )
    return Modality(
        name="visible",
        cameras=vcams,
        scale_mat=scale_mat,
        masks=out["masks"],
        images=out["images"],
        stokes=out.get("stokes"),
        angles_rad=np.deg2rad([0.0, 45.0, 90.0, 135.0]),
        meta={
            "material": config.material,
            "spp": config.visible_spp,
            "stereo_R": R_s,
            "stereo_t": t_s,
        },
    )


def vertex_ground_truth(mesh: trimesh.Trimesh, config: SimConfig) -> tuple[np.ndarray, np.ndarray]:
    """``(V,)`` float64 temperature (kelvin) and ``(V,)`` η (float64, complex128 where a
    part is a metal) at each vertex of ``mesh``; ``config.temperature`` resolved. A vertex
    takes the η of the part of the first face that uses it."""
    temps = surface_temperature(np.asarray(mesh.vertices), config)
    parts = part_ids(mesh)
    vpart = np.zeros(len(mesh.vertices), dtype=np.int64)
    faces = np.asarray(mesh.faces)
    # assigning in reverse face order leaves each vertex with its first face's part
    vpart[faces[::-1].ravel()] = np.repeat(parts[::-1], 3)
    etas = np.asarray(config.etas)
    vertex_eta = etas[np.minimum(vpart, len(etas) - 1)]
    if not np.iscomplexobj(vertex_eta):
        vertex_eta = vertex_eta.astype(np.float64)
    return temps.astype(np.float64), vertex_eta


def simulate_scene(
    mesh: trimesh.Trimesh,
    out: str | Path | None,
    config: SimConfig | None = None,
    progress: bool = True,
    object_name: str | None = None,
) -> Scene:
    """Simulate a turntable capture of ``mesh`` and write it to the folder ``out``.

    Args:
        mesh: the object in world units (metres), z-up, standing on z = 0 (see
            :func:`tpmvs.simulate.load_object`); ``face_attributes["part"]`` picks
            the η of each face.
        out: scene folder to write (replaced if it is a scene), or None to only
            return the scene.
        config: the capture; None: :class:`SimConfig` defaults.
        progress: show progress bars.
        object_name: what the mesh is (a built-in name or a file), for ``scene.json``.

    Returns:
        The :class:`~tpmvs.data.types.Scene` (thermal modality with ``images``,
        ``stokes``, ``aolp``; optional visible; ``gt.thermal_normals``,
        ``gt.vertex_temperature_K`` and ``gt.vertex_eta`` per vertex of ``mesh``).
    """
    config = config or SimConfig()
    if len(mesh.faces) == 0:
        raise InputError("mesh", "has no faces")
    if config.temperature is not None:
        config = dataclasses.replace(config, temperature=config.temperature.for_mesh(mesh))
    start = time.perf_counter()
    cams = thermal_cameras(mesh, config)
    scale_mat = bounding_sphere_scale_mat(mesh.vertices)
    th = render_thermal(mesh, cams, config, progress)
    cams = [output_camera(c, config) for c in cams]  # a mosaic's demosaiced pixels

    thermal = Modality(
        name="thermal",
        cameras=cams,
        scale_mat=scale_mat,
        masks=th["masks"],
        stokes=th["stokes"],
        images=th["images"],
        angles_rad=output_angles_rad(config),
        aolp=np.asarray(polarimetry.aolp(th["stokes"]), dtype=np.float32),
        meta=_thermal_meta(config),
    )
    visible = _visible_modality(mesh, cams, scale_mat, config, progress) if config.visible else None
    sim = config.to_json()
    sim["distance_m"] = float(np.linalg.norm(cams[0].center - 0.5 * mesh.bounds.sum(0)))
    sim.update(object=object_name, seconds=round(time.perf_counter() - start, 3))
    meta = {"units": "m", "simulation": sim}
    vertex_t, vertex_eta = vertex_ground_truth(mesh, config)
    scene = Scene(
        root=Path(out) if out is not None else Path("."),
        meta=meta,
        thermal=thermal,
        visible=visible,
        gt=GroundTruth(
            thermal_normals=th["normals"],
            visible_normals=None if visible is None else world_normals(mesh, visible.cameras),
            vertex_temperature_K=vertex_t,
            vertex_eta=vertex_eta,
        ),
    )
    if out is not None:
        write_scene(out, scene, gt_mesh=mesh)
        scene.gt.mesh_path = Path(out) / "gt" / "mesh.ply"
    return scene
