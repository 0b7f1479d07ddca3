"""Evaluate one reconstruction folder against its scene's ground truth.

``evaluate_run(OUT, SCENE)`` reads ``OUT/mesh.ply`` (world units) and the
scene's ``gt/``, aligns the mesh (ICP by default, as the paper does), computes
the Chamfer distance and F-score, the normal angular error over the ground-truth
thermal views, and writes ``OUT/metrics.json`` and ``OUT/eval/`` error maps.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from tpmvs._lock import locks_folder
from tpmvs.data.types import Scene
from tpmvs.errors import InputError, SceneError
from tpmvs.evaluate.align import ALIGN_KINDS, align_meshes
from tpmvs.evaluate.distances import chamfer, load_mesh
from tpmvs.evaluate.normals import normal_error, render_normal_maps
from tpmvs.evaluate.report import save_error_map, write_json

METRICS_FILE = "metrics.json"


def _load(scene: str | Path | Scene) -> Scene:
    if isinstance(scene, Scene):
        return scene
    from tpmvs.data.io import load_scene

    return load_scene(scene, modalities=("thermal",))


@locks_folder("out_dir")
def evaluate_run(
    out_dir: str | Path,
    scene: str | Path | Scene,
    align: str = "icp",
    mesh_path: str | Path | None = None,
    n_points: int = 50_000,
    threshold_rel: float = 0.01,
    error_maps: bool = True,
    regions: bool = True,
    max_error_deg: float = 45.0,
    seed: int = 0,
    progress: bool = True,
) -> dict[str, Any]:
    """Compute the metrics of a reconstruction and write ``OUT/metrics.json``.

    Args:
        out_dir: reconstruction folder holding ``mesh.ply`` (world units).
        scene: the scene folder (or a loaded :class:`Scene`) with ``gt/mesh.ply``.
        align: ``"icp"`` (rigid, Besl & McKay) or ``"none"``.
        mesh_path: mesh to evaluate instead of ``OUT/mesh.ply``.
        n_points: surface samples per mesh for the Chamfer distance.
        threshold_rel: F-score threshold as a fraction of the GT bbox diagonal.
        error_maps: write ``OUT/eval/normal_error_<iii>.png`` per view.
        regions: per-region diagnostics (``tpmvs.evaluate.regions``): ``regions`` and
            ``chamfer_observed_rel`` in the metrics, ``OUT/eval/error.ply`` (GT mesh
            with per-vertex signed error) and ``OUT/eval/error_render.png``.
        max_error_deg: top of the error maps' colour scale.
        seed: sampling seed.
        progress: show progress bars.

    Returns:
        The metrics (also written to ``OUT/metrics.json``): ``chamfer``,
        ``chamfer_rel``, ``accuracy``, ``completeness``, ``precision``, ``recall``,
        ``fscore``, ``threshold`` (scene units), ``normal_mae_deg``,
        ``normal_median_deg``, ``coverage``, ``alignment`` ``{kind, R, t, scale, ...}``,
        ``normal_reference`` and ``per_view_normal_mae_deg``; ``thermography``
        (temperature and η error, :mod:`tpmvs.evaluate.thermography`) when
        ``OUT/thermography/mesh.ply`` exists and the scene has that truth.

    Raises:
        SceneError: if the mesh or the ground-truth mesh is missing or unreadable.
        InputError: for an unknown ``align``.
    """
    if align not in ALIGN_KINDS:
        raise InputError("align", f"must be one of {ALIGN_KINDS}, got {align!r}")
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    pred = load_mesh(mesh_path if mesh_path is not None else out_dir / "mesh.ply")
    sc = _load(scene)
    if sc.gt.mesh_path is None:
        raise SceneError(Path(sc.root) / "gt" / "mesh.ply", "ground-truth mesh missing")
    gt = load_mesh(sc.gt.mesh_path)

    alignment = align_meshes(pred, gt, align, seed=seed)
    pred_al = alignment.apply_mesh(pred)
    ch = chamfer(pred_al, gt, n_points=n_points, threshold_rel=threshold_rel, seed=seed)

    cams = sc.thermal.cameras
    if sc.gt.thermal_normals is not None:
        gt_normals, reference = sc.gt.thermal_normals, "gt/thermal_normals"
    else:  # no stored maps: ray-cast the GT mesh into the same cameras
        gt_normals, reference = render_normal_maps(gt, cams), "gt/mesh.ply"
    pred_normals = render_normal_maps(pred_al, cams, progress=progress)
    ne = normal_error(pred_normals, gt_normals)

    metrics: dict[str, Any] = {
        **ch.to_dict(),
        "normal_mae_deg": ne.mae_deg,
        "normal_median_deg": ne.median_deg,
        "coverage": ne.coverage,
        "normal_pixels": ne.n_pixels,
        "normal_reference": reference,
        "per_view_normal_mae_deg": ne.per_view_mae_deg,
        "alignment": alignment.to_dict(),
        "mesh": str(mesh_path if mesh_path is not None else out_dir / "mesh.ply"),
        "scene": str(sc.root),
        "units": sc.meta.get("units", "m"),
        "seconds": time.perf_counter() - t0,
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    if error_maps:
        views = tqdm(range(len(cams)), desc="error maps", disable=not progress, leave=False)
        for i in views:
            mae = ne.per_view_mae_deg[i]
            title = f"view {i:03d}  MAE {mae:.1f}°" if np.isfinite(mae) else f"view {i:03d}"
            save_error_map(
                out_dir / "eval" / f"normal_error_{i:03d}.png",
                ne.error_deg[i],
                max_error_deg,
                title,
            )
    if regions:
        from tpmvs.evaluate.regions import evaluate_regions

        metrics.update(
            evaluate_regions(pred_al, gt, cams, out_dir / "eval", n_points, threshold_rel, seed)
        )
    th_dir = out_dir / "thermography"
    if (th_dir / "mesh.ply").exists():  # `tpmvs thermography` ran: its T and η error too
        from tpmvs.evaluate.thermography import evaluate_thermography

        th = evaluate_thermography(th_dir, sc.root, renders=error_maps)
        if th is not None:
            metrics["thermography"] = th
    write_json(out_dir / METRICS_FILE, metrics)
    return metrics
