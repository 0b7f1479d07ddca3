"""From a mesh and a scene to per-vertex temperature and η, and the output folder.

Reads only what a real capture has: the thermal images (their Stokes), masks,
cameras, the mesh, the radiometric map (docs/scene-format.md) and the
environment from background pixels — never ``scene.json["simulation"]`` nor
``gt/`` (those are for :mod:`tpmvs.evaluate.thermography`).
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from tpmvs.data.types import Scene
from tpmvs.errors import InputError, SceneError
from tpmvs.recon.reliability import estimate_image_noise, stokes_noise_std
from tpmvs.thermography.estimate import (
    ThermographyConfig,
    ThermographyResult,
    estimate_temperature_eta,
)
from tpmvs.thermography.observe import observe
from tpmvs.thermography.radiometry import (
    Radiometry,
    environment_radiance,
    radiance_stokes,
    scene_radiometry,
)


def image_noise(scene: Scene, rad: Radiometry, s0: np.ndarray) -> tuple[float, float, str]:
    """Noise of s0 and of s1/s2 in radiance, and how it was found.

    With ≥ 4 polarizer angles: the misfit of the Stokes model over the object
    pixels of up to 6 views (:func:`tpmvs.recon.reliability.estimate_image_noise`);
    for a mosaic camera, whose four samples of a block see four points, that of the
    background far from the object (:func:`tpmvs.recon.methods.stokes_noise`).
    Otherwise the spread of the background's s0 (uniform environment).
    """
    m = scene.thermal
    four = m.images is not None and m.angles_rad is not None and len(m.angles_rad) >= 4
    if four and (m.meta or {}).get("mosaic"):
        from tpmvs.recon.methods import stokes_noise

        try:
            s0s, s1s = stokes_noise(m)
        except InputError:
            s0s = 0.0
        if s0s > 0:
            return s0s * rad.gain, s1s * rad.gain, "Stokes-model misfit of the background"
    elif four:
        pick = np.linspace(0, m.n_views - 1, min(6, m.n_views)).round().astype(int)
        sigma = estimate_image_noise(m.images[pick], m.angles_rad, m.masks[pick]) * rad.gain
        if sigma > 0:
            s0s, s1s = stokes_noise_std(sigma, m.angles_rad)
            return s0s, s1s, "Stokes-model misfit of the polarizer images"
    bg = s0[~m.masks]
    mad = float(np.median(np.abs(bg - np.median(bg)))) * 1.4826
    sigma = max(mad, 1e-6 * float(np.median(np.abs(bg))) + 1e-12)
    return sigma, sigma * np.sqrt(2), "background s0 spread"


def measure(
    mesh: trimesh.Trimesh,
    scene: Scene,
    config: ThermographyConfig | None = None,
    radiometry: tuple[float, float] | None = None,
) -> tuple[ThermographyResult, Radiometry, dict[str, Any]]:
    """Temperature and η at every vertex of ``mesh`` (world units) from ``scene``.

    Args:
        mesh: the surface (e.g. a run's ``mesh.ply``, or ``gt/mesh.ply``).
        scene: a loaded scene with a thermal modality holding Stokes.
        config: estimator settings (its band is replaced by the scene's).
        radiometry: ``(gain, offset)`` counts→radiance map given by the user.

    Returns:
        ``(result, radiometry, info)``; ``info`` holds timings and the noise source.
    """
    if scene.thermal is None or scene.thermal.stokes is None:
        raise SceneError(scene.root, "thermography needs thermal Stokes images")
    t0 = time.perf_counter()
    rad = scene_radiometry(scene.thermal, str(Path(scene.root) / "scene.json"), radiometry)
    cfg = replace(config or ThermographyConfig(), band_m=rad.band_m)
    stokes = radiance_stokes(scene.thermal, rad)
    E = environment_radiance(stokes[..., 0], scene.thermal.masks)
    if rad.absolute and not E > 0:
        raise SceneError(
            scene.root,
            f"environment radiance {E:g} is not positive: check the radiometric map (gain, offset)",
        )
    if not rad.absolute:
        # uncalibrated: a placeholder scale that makes the environment a room
        # (only η and the radiance contrast are meaningful then)
        from tpmvs.physics import band_radiance

        ref = float(band_radiance(296.15, *rad.band_m))
        scale = ref / E if E > 0 else 1.0
        stokes, E = stokes * scale, ref
        rad = replace(rad, gain=scale)
    sigma0, sigma1, noise_src = image_noise(scene, rad, stokes[..., 0])
    t1 = time.perf_counter()
    obs = observe(
        mesh, scene.thermal, stokes=stokes, mirror=cfg.self_reflection, sampling=cfg.sampling
    )
    t2 = time.perf_counter()
    h = cfg.node_px * pixel_footprint(mesh, scene.thermal.cameras)
    faces = np.asarray(mesh.faces)
    node, n_nodes = cluster_vertices(np.asarray(mesh.vertices), h) if h > 0 else (None, 0)
    if node is not None:
        obs_n = replace(
            obs,
            vertex=node[obs.vertex],
            corners=node[obs.corners],
            self_hit=np.where(obs.self_hit >= 0, node[np.maximum(obs.self_hit, 0)], -1),
            n_vertices=n_nodes,
        )
        res = estimate_temperature_eta(obs_n, node[faces], E, sigma0, sigma1, cfg)
        res = expand(res, node, obs, np.asarray(mesh.vertices), h)
    else:
        res = estimate_temperature_eta(obs, faces, E, sigma0, sigma1, cfg)
    t3 = time.perf_counter()
    info = {
        "noise_source": noise_src,
        "unknowns": 2 * (n_nodes if node is not None else len(mesh.vertices)),
        "node_size": h,
        "seconds": {"load_radiometry": t1 - t0, "observe": t2 - t1, "estimate": t3 - t2},
    }
    return res, rad, info


def pixel_footprint(mesh: trimesh.Trimesh, cameras) -> float:
    """Median size on the object of one pixel (world units): camera distance over the
    focal length, over the views."""
    c = np.asarray(mesh.bounding_box.centroid)
    return float(np.median([np.linalg.norm(cam.center - c) / cam.K[0, 0] for cam in cameras]))


def cluster_vertices(vertices: np.ndarray, h: float) -> tuple[np.ndarray, int]:
    """Vertices grouped by a grid of cell size ``h``: ``(V,)`` node id and node count.
    The unknowns live on the nodes: a reconstruction's marching-cubes mesh has many
    vertices per pixel, and one unknown per pixel footprint is what the images resolve."""
    keys = np.floor((vertices - vertices.min(0)) / h).astype(np.int64)
    _, node = np.unique(keys, axis=0, return_inverse=True)
    node = node.ravel()
    return node, int(node.max()) + 1


def expand(
    res: ThermographyResult, node: np.ndarray, obs, vertices: np.ndarray, h: float
) -> ThermographyResult:
    """Node results onto the mesh vertices. Counts and uncertainties: the vertex's own
    node's. Temperatures and η: a Gaussian-weighted mean (σ = h/2) of the nodes whose
    centroid lies within ``h`` of the vertex (its own always included), so that the
    cells do not show as blocks where the field varies."""
    from scipy.spatial import cKDTree

    own = ("temperature_std_K", "eta_std", "n_views", "n_views_grazing")
    smooth = ("radiance", "temperature_K", "eta", "temperature_naive_K",
              "temperature_naive_grazing_K")  # fmt: skip
    n = int(node.max()) + 1
    cnt = np.bincount(node, minlength=n).astype(np.float64)
    cent = np.stack([np.bincount(node, vertices[:, k], n) for k in range(3)], 1) / cnt[:, None]
    k = min(8, n)
    dist, idx = cKDTree(cent).query(vertices, k=k)
    dist, idx = dist.reshape(len(vertices), k), idx.reshape(len(vertices), k)
    w = np.exp(-0.5 * (dist / (0.5 * h)) ** 2) * (dist <= h)
    w = np.concatenate([w, np.ones((len(vertices), 1))], 1)  # the vertex's own node
    idx = np.concatenate([idx, node[:, None]], 1)
    out = {name: getattr(res, name)[node] for name in own}
    for name in smooth:
        vals = getattr(res, name)[idx]
        ok = np.isfinite(vals)
        wk = np.where(ok, w, 0.0)
        tot = wk.sum(1)
        mean = np.where(ok, vals, 0.0).__mul__(wk).sum(1) / np.where(tot > 0, tot, 1.0)
        out[name] = np.where(tot > 0, mean, np.nan)
    return replace(res, obs=obs, **out)


def run_thermography(
    run_dir: str | Path,
    scene_dir: str | Path,
    config: ThermographyConfig | None = None,
    mesh_path: str | Path | None = None,
    out_dir: str | Path | None = None,
    radiometry: tuple[float, float] | None = None,
    renders: bool = True,
) -> dict[str, Any]:
    """Measure a run's mesh and write ``RUN/thermography/`` (see
    :func:`tpmvs.thermography.outputs.write_outputs`). Returns the summary dict."""
    from tpmvs.data.io import load_scene
    from tpmvs.data.meshes import read_mesh
    from tpmvs.thermography.outputs import write_outputs

    run_dir = Path(run_dir)
    mesh_file = Path(mesh_path) if mesh_path is not None else run_dir / "mesh.ply"
    mesh = read_mesh(mesh_file)
    scene = load_scene(scene_dir, modalities=("thermal",))
    res, rad, info = measure(mesh, scene, config, radiometry)
    out = Path(out_dir) if out_dir is not None else run_dir / "thermography"
    return write_outputs(
        out,
        mesh,
        scene,
        res,
        rad,
        info,
        config or ThermographyConfig(),
        renders=renders,
        mesh_file=mesh_file,
    )
