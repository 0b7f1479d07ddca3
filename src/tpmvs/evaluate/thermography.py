"""Temperature and refractive-index error of a thermography output against the truth.

The truth lives on the ground-truth mesh: ``gt/vertex_temperature_K.npy`` and
``gt/vertex_eta.npy`` (aligned with ``gt/mesh.ply``'s vertices) when the scene
has them; otherwise, for older simulated scenes, the uniform
``simulation.t_object_K`` and the η of each part (``simulation.eta``, the GT
mesh's face ``part``). Each vertex of the measured mesh takes the truth of the
nearest GT vertex. Evaluation only: the estimate never reads any of this.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from tpmvs._atomic import atomic_write_json
from tpmvs._safe_json import read_json
from tpmvs.data.meshes import read_mesh
from tpmvs.errors import SceneError


def read_vertex_properties(path: str | Path) -> tuple[trimesh.Trimesh, dict[str, np.ndarray]]:
    """A thermography ``mesh.ply`` and its per-vertex scalar properties (through
    trimesh, as a user would read it)."""
    mesh = trimesh.load(str(path), process=False, force="mesh")
    raw = mesh.metadata.get("_ply_raw", {}).get("vertex", {}).get("data")
    if raw is None or "temperature_K" not in raw.dtype.names:
        raise SceneError(path, "has no per-vertex temperature_K property")
    props = {
        n: np.asarray(raw[n]).astype(np.float64).ravel()
        for n in raw.dtype.names
        if n not in ("x", "y", "z")
    }
    return mesh, props


def ground_truth(scene_dir: str | Path) -> tuple[trimesh.Trimesh, np.ndarray, np.ndarray] | None:
    """``(gt_mesh, T (V,), η (V,))`` of a scene, or None when it has no truth."""
    root = Path(scene_dir)
    gt_path = root / "gt" / "mesh.ply"
    if not gt_path.exists():
        return None
    t_file, e_file = root / "gt" / "vertex_temperature_K.npy", root / "gt" / "vertex_eta.npy"
    if t_file.exists() and e_file.exists():
        gt = read_mesh(gt_path, process=False)
        T = np.load(t_file).astype(np.float64)
        eta = np.real(np.load(e_file)).astype(np.float64)
        if len(T) != len(gt.vertices) or len(eta) != len(gt.vertices):
            raise SceneError(t_file, "does not match gt/mesh.ply's vertex count")
        return gt, T, eta
    sim = read_json(root / "scene.json").get("simulation") or {}
    if "t_object_K" not in sim or sim.get("temperature") not in (None, {}):
        return None
    gt = trimesh.load(str(gt_path), process=False, force="mesh")
    etas = np.atleast_1d(np.asarray(sim.get("eta", 1.5), dtype=np.float64))
    part = np.zeros(len(gt.faces), dtype=np.int64)
    raw = gt.metadata.get("_ply_raw", {}).get("face", {}).get("data")
    if raw is not None and "part" in (raw.dtype.names or ()):
        part = np.asarray(raw["part"]).astype(np.int64).ravel()
    vpart = np.zeros(len(gt.vertices), dtype=np.int64)
    vpart[np.asarray(gt.faces).ravel()] = np.repeat(part, 3)
    eta = etas[np.minimum(vpart, len(etas) - 1)]
    return gt, np.full(len(gt.vertices), float(sim["t_object_K"])), eta


def _errors(err: np.ndarray, w: np.ndarray | None = None) -> dict[str, float]:
    ok = np.isfinite(err) & (True if w is None else w > 0)
    if not ok.any():
        return {"mae_K": float("nan"), "n": 0}
    e = err[ok]
    wk = None if w is None else w[ok]
    return {
        "mae_K": float(np.average(np.abs(e), weights=wk)),
        "bias_K": float(np.average(e, weights=wk)),
        "rmse_K": float(np.sqrt(np.average(e**2, weights=wk))),
        "median_abs_K": float(np.median(np.abs(e))),
        "n": int(ok.sum()),
    }


def thermography_errors(
    props: dict[str, np.ndarray], vertices: np.ndarray, truth: tuple
) -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
    """Metrics of per-vertex ``props`` (a thermography mesh.ply's) at ``vertices``
    against ``truth`` (:func:`ground_truth`); also the truth moved onto the vertices."""
    from scipy.spatial import cKDTree

    gt, T_gt, eta_gt = truth
    dist, nn = cKDTree(np.asarray(gt.vertices)).query(np.asarray(vertices))
    T_true, eta_true = T_gt[nn], eta_gt[nn]
    T, naive = props["temperature_K"], props["temperature_naive_K"]
    seen = np.isfinite(T)
    n_g = props.get("n_views_grazing", np.zeros_like(T))
    naive_g = props.get("temperature_naive_grazing_K", np.full_like(T, np.nan))
    corr = _errors(T - T_true)
    corr_g = _errors(T - T_true, n_g)
    nai = _errors(naive - T_true)
    nai_g = _errors(naive_g - T_true, n_g)
    corr["silhouette_mae_K"], nai["silhouette_mae_K"] = corr_g["mae_K"], nai_g["mae_K"]
    corr["silhouette_n_obs"] = nai["silhouette_n_obs"] = float(n_g[np.isfinite(naive_g)].sum())
    std = props.get("temperature_std_K")
    calib = {}
    if std is not None:
        z = np.abs(T - T_true) / std
        z = z[np.isfinite(z)]
        if len(z):
            calib = {
                "within_1sigma": float((z < 1).mean()),
                "within_2sigma": float((z < 2).mean()),
                "median_std_K": float(np.nanmedian(std)),
            }
    parts = []
    eta = props["eta"]
    for val in np.unique(np.round(eta_true[seen], 6)):
        sel = seen & (np.abs(eta_true - val) < 1e-6)
        if not sel.any():
            continue
        e = eta[sel]
        ws = 1.0 / np.maximum(props.get("eta_std", np.ones_like(eta))[sel], 1e-4) ** 2
        ok = np.isfinite(e) & np.isfinite(ws)
        parts.append(
            {
                "eta_true": float(val),
                "vertices": int(sel.sum()),
                "eta_median": float(np.median(e[ok])),
                "eta_weighted_mean": float(np.average(e[ok], weights=ws[ok])),
                "eta_mae": float(np.mean(np.abs(e[ok] - val))),
                "eta_median_error": float(np.median(e[ok]) - val),
            }
        )
    metrics = {
        "corrected": corr,
        "naive": nai,
        "uncertainty": calib,
        "eta_parts": parts,
        "eta_mae": float(np.nanmean(np.abs(eta - eta_true)[seen])) if seen.any() else None,
        "coverage": float(seen.mean()),
        "truth_transfer_distance": {"median": float(np.median(dist)), "max": float(dist.max())},
        "truth_range_K": [float(T_true.min()), float(T_true.max())],
    }
    if T_true.max() - T_true.min() > 1.0:  # a non-uniform truth: where it is warmer
        warm = seen & (T_true > T_true.min() + 1.0)
        metrics["warm_region"] = {
            "vertices": int(warm.sum()),
            "corrected_mae_K": float(np.nanmean(np.abs(T - T_true)[warm])),
            "naive_mae_K": float(np.nanmean(np.abs(naive - T_true)[warm])),
            "peak_true_K": float(T_true[seen].max()),
            "peak_estimated_K": float(np.nanpercentile(T[seen], 99.9)),
            "correlation": float(np.corrcoef(T[warm], T_true[warm])[0, 1])
            if warm.sum() > 2
            else None,
        }
    return metrics, T_true, eta_true


def evaluate_thermography(
    th_dir: str | Path,
    scene_dir: str | Path,
    mesh_path: str | Path | None = None,
    renders: bool = True,
) -> dict[str, Any] | None:
    """Compare ``th_dir/mesh.ply`` (from :func:`tpmvs.thermography.run_thermography`)
    with the scene's truth; write ``th_dir/metrics.json`` and, with ``renders``,
    ``temperature_error.png`` (signed error, three views) and ``temperature_truth.png``.
    Returns the metrics, or None when the scene has no truth."""
    th_dir = Path(th_dir)
    truth = ground_truth(scene_dir)
    if truth is None:
        return None
    mesh, props = read_vertex_properties(th_dir / "mesh.ply")
    metrics, T_true, _ = thermography_errors(props, np.asarray(mesh.vertices), truth)
    metrics["mesh"] = str(mesh_path) if mesh_path is not None else None
    if renders:
        from tpmvs.data.io import load_scene
        from tpmvs.simulate.raycast import MeshCaster
        from tpmvs.thermography.outputs import pick_views, render_figure

        scene = load_scene(scene_dir, modalities=("thermal",))
        cams = [scene.thermal.cameras[i] for i in pick_views(scene.thermal.n_views)]
        caster = MeshCaster(mesh)
        err = props["temperature_K"] - T_true
        nerr = props["temperature_naive_K"] - T_true
        # one scale for both error maps, so that they compare at a glance
        both = np.abs(np.concatenate([err, nerr]))
        lim = float(np.nanpercentile(both, 99)) if np.isfinite(both).any() else 1.0
        lim = max(lim, 0.1)
        render_figure(
            th_dir / "temperature_error.png",
            mesh,
            cams,
            err,
            -lim,
            lim,
            "estimate - truth (K)",
            "temperature error (angle- and η-corrected)",
            cmap="coolwarm",
            caster=caster,
        )
        lo, hi = float(np.min(T_true)), float(np.max(T_true))
        lo, hi = (lo - 0.5, hi + 0.5) if hi - lo < 1 else (lo, hi)
        summary = th_dir / "summary.json"
        if summary.exists():  # the estimate's colour range, so that the two compare
            rng = read_json(summary).get("colour_range_K")
            if isinstance(rng, list) and len(rng) == 2:
                lo, hi = float(rng[0]), float(rng[1])
        render_figure(
            th_dir / "temperature_truth.png",
            mesh,
            cams,
            T_true,
            lo,
            hi,
            "temperature (K)",
            "ground truth",
            caster=caster,
        )
        render_figure(
            th_dir / "temperature_naive_error.png",
            mesh,
            cams,
            nerr,
            -lim,
            lim,
            "naive - truth (K)",
            "naive 2D answer (constant emissivity): error",
            cmap="coolwarm",
            caster=caster,
        )
    atomic_write_json(th_dir / "metrics.json", metrics)
    return metrics
