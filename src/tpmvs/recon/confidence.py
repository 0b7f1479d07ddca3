"""Where a reconstruction rests on its data, without ground truth: per-vertex support.

A surface point is shaped by the TSC term in the views that see it, each weighted
by how much of its AoLP is signal (:mod:`tpmvs.recon.reliability`) and by ``sin²θ``
(θ between the normal and the view's optical axis: the squared length of the
camera-frame normal's image-plane part, whose azimuth the AoLP is, SPEC §1). Their sum is the
point's **support**, in effective views. Where it is below one, nothing but the
silhouettes and the smoothness of the field placed the surface: the inside of a cup
(a cavity at one temperature radiates almost unpolarized light), an underside that
no view of the ring sees. The **residual** is the support-weighted mean difference
between the AoLP the mesh predicts and the AoLP measured: a surface that the data
disagree with (a filled concavity whose walls' AoLP says otherwise) shows there.

:func:`vertex_confidence` computes both; :func:`write_confidence` writes
``confidence.ply`` (the mesh with per-vertex ``support``, ``residual_deg`` and
``views``, coloured) and ``confidence.png`` (three renders). Neither needs ground
truth; ``benchmarks/results/suite.md`` measures how well they point at the error.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from tpmvs.geometry import Camera, normal_azimuth

__all__ = ["confidence_colors", "summary_line", "vertex_confidence", "write_confidence"]

RESIDUAL_MAX_DEG = 30.0
"""Top of the residual's colour scale."""


def vertex_confidence(
    mesh: trimesh.Trimesh,
    cameras: list[Camera],
    masks: np.ndarray,
    aolp: np.ndarray,
    weights: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Per-vertex support and AoLP residual of a mesh against the views.

    Args:
        mesh: the reconstruction, world units (its vertex normals point outwards).
        cameras: the views' cameras.
        masks: ``(V, H, W)`` bool object masks; a view whose mask does not cover a
            vertex's pixel gives it nothing.
        aolp: ``(V, H, W)`` measured AoLP (radians) as the data term reads it (after
            any phase flips: a cold object's is turned by 90°).
        weights: ``(V, H, W)`` share of each pixel's AoLP that is signal, in [0, 1]
            (:func:`tpmvs.recon.reliability.aolp_reliability`); None: 1 everywhere.

    Returns:
        ``views`` ``(N,)`` int (views that see the vertex inside their mask),
        ``support`` ``(N,)`` (``Σ w sin²θ`` over them, effective views) and
        ``residual_deg`` ``(N,)`` (``Σ w sin²θ |Δ AoLP|`` / support, degrees; NaN
        where the support is 0).
    """
    from tpmvs.evaluate.regions import visibility_matrix

    verts = np.asarray(mesh.vertices, np.float64)
    normals = np.asarray(mesh.vertex_normals, np.float64)
    vis = visibility_matrix(verts, normals, mesh, cameras)
    n = len(verts)
    views = np.zeros(n, np.int64)
    support = np.zeros(n)
    weighted = np.zeros(n)
    for j, cam in enumerate(cameras):
        idx = np.nonzero(vis[:, j])[0]
        if idx.size == 0:
            continue
        xc = verts[idx] @ cam.R.T + cam.t
        u = np.rint(cam.K[0, 0] * xc[:, 0] / xc[:, 2] + cam.K[0, 2]).astype(np.int64)
        v = np.rint(cam.K[1, 1] * xc[:, 1] / xc[:, 2] + cam.K[1, 2]).astype(np.int64)
        u, v = np.clip(u, 0, cam.width - 1), np.clip(v, 0, cam.height - 1)
        inside = np.asarray(masks[j], bool)[v, u]
        idx, u, v = idx[inside], u[inside], v[inside]
        nc = normals[idx] @ cam.R.T
        sin2 = nc[:, 0] ** 2 + nc[:, 1] ** 2
        w = sin2 if weights is None else sin2 * np.asarray(weights[j], np.float64)[v, u]
        obs = np.asarray(aolp[j], np.float64)[v, u]
        diff = np.abs((normal_azimuth(nc) - obs + np.pi / 2) % np.pi - np.pi / 2)
        good = np.isfinite(diff) & np.isfinite(w)
        np.add.at(views, idx, 1)
        np.add.at(support, idx[good], w[good])
        np.add.at(weighted, idx[good], (w * np.degrees(diff))[good])
    with np.errstate(invalid="ignore", divide="ignore"):
        residual = np.where(support > 0, weighted / support, np.nan)
    return {"views": views, "support": support, "residual_deg": residual}


def confidence_colors(conf: dict[str, np.ndarray], min_support: float = 1.0) -> np.ndarray:
    """``(N, 4)`` uint8: the residual on ``viridis`` (0 to 30°, yellow is worst), grey
    where the support is below ``min_support`` (no polarization evidence)."""
    import matplotlib

    res = np.nan_to_num(conf["residual_deg"], nan=RESIDUAL_MAX_DEG)
    rgba = matplotlib.colormaps["viridis"](np.clip(res / RESIDUAL_MAX_DEG, 0, 1))
    out = (255 * rgba).astype(np.uint8)
    out[conf["support"] < min_support, :3] = 150
    return out


def write_confidence(
    out_dir: Path, mesh: trimesh.Trimesh, conf: dict[str, np.ndarray], cameras: list[Camera]
) -> dict[str, float]:
    """Write ``confidence.ply`` and ``confidence.png`` into ``out_dir``; returns the
    summary that ``confidence.json`` and the command line report: the area shares
    ``weak_share`` (support below one) and ``residual_over_15deg_share`` (supported,
    residual above 15°), and the median residual. In the PLY, ``residual_deg`` is −1
    where no view supports the vertex."""
    from tpmvs._atomic import atomic_write_bytes
    from tpmvs.evaluate.regions import render_colored

    colors = confidence_colors(conf)
    m = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    m.visual.vertex_colors = colors
    m.vertex_attributes["support"] = conf["support"].astype(np.float64)
    m.vertex_attributes["residual_deg"] = np.nan_to_num(conf["residual_deg"], nan=-1.0)
    m.vertex_attributes["views"] = conf["views"].astype(np.int32)
    data = trimesh.exchange.ply.export_ply(m, encoding="binary", include_attributes=True)
    atomic_write_bytes(Path(out_dir) / "confidence.ply", data)
    render_colored(
        Path(out_dir) / "confidence.png",
        mesh,
        colors,
        cameras,
        ("viridis", 0.0, RESIDUAL_MAX_DEG, "AoLP residual (°)"),
        "where the data hold the surface: AoLP residual (grey: less than one effective view)",
    )
    area = _vertex_area(mesh)
    total = max(float(area.sum()), 1e-30)
    weak = conf["support"] < 1.0
    off = np.nan_to_num(conf["residual_deg"], nan=0.0) > 15.0
    return {
        "weak_share": float(area[weak].sum() / total),
        "residual_over_15deg_share": float(area[off & ~weak].sum() / total),
        "median_residual_deg": float(np.nanmedian(conf["residual_deg"]))
        if np.isfinite(conf["residual_deg"]).any()
        else float("nan"),
    }


def summary_line(summary: dict, picture: Path | str) -> str:
    """The one line ``tpmvs reconstruct`` and ``tpmvs demo`` print about the map."""
    return (
        f"confidence: {100 * summary['weak_share']:.1f} % of the surface rests on less than "
        f"one effective view of polarization (grey), "
        f"{100 * summary['residual_over_15deg_share']:.1f} % disagrees with the AoLP by more "
        f"than 15° (yellow): {picture}"
    )


def _vertex_area(mesh: trimesh.Trimesh) -> np.ndarray:
    """A third of the area of the faces around each vertex."""
    area = np.zeros(len(mesh.vertices))
    np.add.at(area, mesh.faces.reshape(-1), np.repeat(mesh.area_faces / 3.0, 3))
    return area
