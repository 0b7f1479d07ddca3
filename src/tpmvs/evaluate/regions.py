"""Where the error lives: per-region diagnostics of a reconstruction.

:func:`region_metrics` samples the ground-truth surface and the (aligned) predicted
one and splits the surface errors by

- **height band** (world z, the turntable's axis; tenths of the GT's height),
- **views that see the point** (0, 1-2, 3-5, 6-11, 12 or more): a point is seen
  by a camera when it projects inside the image and the camera's ray to it hits
  the GT surface there first (ray casting, so self-occlusion counts),
- **curvature**, as the radius of curvature in *pixels* at the cameras' distance
  (below 2 px: thin parts and sharp creases; 2-5, 5-20, 20 px or more: flat),

and reports the share of the GT surface that no view sees together with the
Chamfer distance restricted to the **observed** surface (GT samples seen by at least
one view; predicted samples whose closest GT point is seen), next to the
whole-surface figure computed from the same samples.

Signed errors: at a GT point ``p`` with outward normal ``n``, the signed distance to
the prediction is ``d · sign((q − p) · n)`` with ``q`` the closest predicted point:
positive where the prediction lies outside the GT (inflated), negative where it
lies inside (shrunk, or missing: then the closest predicted surface is farther in).

:func:`write_error_ply` writes the GT mesh with the per-vertex signed error (and the
number of views that see the vertex) as PLY vertex properties, with colours;
:func:`render_error` renders it from two views of the capture and one from below.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from tpmvs.errors import InputError
from tpmvs.evaluate.distances import point_to_surface, sample_surface
from tpmvs.geometry import Camera, pixel_grid, pixel_rays

VIEW_BINS = ((0, 0), (1, 2), (3, 5), (6, 11), (12, 10**9))
"""Inclusive ranges of the number of views that see a point."""
CURVATURE_BINS_PX = (0.0, 2.0, 5.0, 20.0, np.inf)
"""Edges of the radius-of-curvature bins, in pixels at the cameras' distance."""
N_BANDS = 10


def _intersector(mesh: trimesh.Trimesh) -> Any:
    try:
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        return RayMeshIntersector(mesh, scale_to_box=False)
    except Exception:  # embreex missing: exact but slower
        from trimesh.ray.ray_triangle import RayMeshIntersector

        return RayMeshIntersector(mesh)


def views_seeing(points, normals, mesh, cameras, tol=None, intersector=None) -> np.ndarray:
    """``(N,)`` number of ``cameras`` that see each surface point of ``mesh``
    (:func:`visibility_matrix`, whose arguments it takes, summed over the views)."""
    return visibility_matrix(points, normals, mesh, cameras, tol, intersector).sum(1)


def visibility_matrix(
    points: np.ndarray,
    normals: np.ndarray,
    mesh: trimesh.Trimesh,
    cameras: list[Camera],
    tol: float | None = None,
    intersector: Any = None,
) -> np.ndarray:
    """``(N, V)`` bool: camera ``v`` sees surface point ``n`` of ``mesh``.

    A camera sees ``p`` (outward normal ``n``) when ``p`` projects inside its image,
    ``n`` faces the camera, and the camera's ray towards ``p`` first meets the mesh
    within ``tol`` of ``p`` (default: 1e-3 of the bounding-box diagonal).
    """
    points = np.asarray(points, np.float64)
    normals = np.asarray(normals, np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or normals.shape != points.shape:
        raise InputError("points", f"must be (N, 3) with (N, 3) normals, got {points.shape}")
    diag = float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))
    tol = 1e-3 * diag if tol is None else tol
    ray = intersector if intersector is not None else _intersector(mesh)
    out = np.zeros((len(points), len(cameras)), bool)
    for j, cam in enumerate(cameras):
        c = -cam.R.T @ cam.t
        xc = points @ cam.R.T + cam.t
        z = xc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = cam.K[0, 0] * xc[:, 0] / z + cam.K[0, 2]
            v = cam.K[1, 1] * xc[:, 1] / z + cam.K[1, 2]
        to_cam = c - points
        cand = (
            (z > 0)
            & (u >= -0.5) & (u < cam.width - 0.5) & (v >= -0.5) & (v < cam.height - 0.5)
            & ((normals * to_cam).sum(1) > 0)
        )  # fmt: skip
        idx = np.nonzero(cand)[0]
        if idx.size == 0:
            continue
        dist = np.linalg.norm(to_cam[idx], axis=1)
        dirs = -to_cam[idx] / dist[:, None]
        origins = np.broadcast_to(c, dirs.shape)
        seen = np.ones(idx.size, bool)  # a ray that misses has nothing in front of p
        loc, ri, _ = ray.intersects_location(origins, dirs, multiple_hits=False)
        if len(ri):
            first = np.linalg.norm(loc - c, axis=1)
            seen[ri] = first >= dist[ri] - tol
        out[idx[seen], j] = True
    return out


def vertex_curvature(mesh: trimesh.Trimesh) -> np.ndarray:
    """``(V,)`` curvature magnitude per vertex: the mean over its edges of
    ``|n_a − n_b| / |x_a − x_b|`` (vertex normals). Exactly ``1/r`` on a sphere of
    radius ``r`` whose vertex normals are radial; 0 on a plane. Vertices at the same
    position (a mesh split at texture seams) are merged first."""
    uniq, inv = np.unique(np.asarray(mesh.vertices), axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    if len(uniq) < len(mesh.vertices):
        merged = trimesh.Trimesh(uniq, inv[mesh.faces], process=False)
        return vertex_curvature(merged)[inv]
    e = mesh.edges_unique
    n = np.asarray(mesh.vertex_normals)
    x = np.asarray(mesh.vertices)
    k = np.linalg.norm(n[e[:, 0]] - n[e[:, 1]], axis=1) / np.maximum(
        np.linalg.norm(x[e[:, 0]] - x[e[:, 1]], axis=1), 1e-300
    )
    nv = len(x)
    total = np.bincount(e[:, 0], k, nv) + np.bincount(e[:, 1], k, nv)
    deg = np.bincount(e[:, 0], minlength=nv) + np.bincount(e[:, 1], minlength=nv)
    return total / np.maximum(deg, 1)


def signed_distance_to(
    points: np.ndarray, normals: np.ndarray, target: trimesh.Trimesh
) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance from surface points (outward ``normals``) to ``target``:
    ``+d`` where ``target`` lies outside along the normal, ``−d`` inside.

    Returns ``signed`` ``(N,)`` and the closest points ``(N, 3)`` on ``target``.
    """
    d, q, _ = point_to_surface(points, target)
    side = np.sign(((q - points) * normals).sum(1))
    return d * np.where(side == 0, 1.0, side), q


def pixel_size(mesh: trimesh.Trimesh, cameras: list[Camera]) -> float:
    """Size of one pixel at the object: median camera distance to the bbox centre / f."""
    centre = 0.5 * (mesh.bounds[0] + mesh.bounds[1])
    d = [np.linalg.norm(-c.R.T @ c.t - centre) / c.K[0, 0] for c in cameras]
    return float(np.median(d))


def _stats(mask, comp, signed, acc_mask, acc, tau, diag) -> dict[str, float | None]:
    n = int(mask.sum())
    share = n / max(len(mask), 1)

    def pct(x):
        return None if x.size == 0 else float(100 * x.mean() / diag)

    return {
        "area_share": share,
        "completeness_pct": pct(comp[mask]),
        "signed_pct": pct(signed[mask]),
        "accuracy_pct": pct(acc[acc_mask]),
        "recall": None if n == 0 else float((comp[mask] <= tau).mean()),
    }


def region_metrics(
    pred: trimesh.Trimesh,
    gt: trimesh.Trimesh,
    cameras: list[Camera],
    n_points: int = 50_000,
    threshold_rel: float = 0.01,
    seed: int = 0,
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Per-region errors of ``pred`` (aligned to ``gt``) seen by ``cameras``.

    Returns:
        ``(metrics, vertex)``: ``metrics`` holds ``chamfer_observed_rel`` and
        ``chamfer_all_rel`` (same samples; relative to the GT diagonal),
        ``unobserved_share`` (area share of GT no view sees), ``thin_recall``
        (recall at the threshold on GT with radius of curvature < 2 px),
        ``pixel_size``, and tables ``by_height``, ``by_views``, ``by_curvature``
        (percent of the diagonal). ``vertex`` holds, per GT vertex, ``error``
        (signed distance to ``pred``, scene units) and ``views``.
    """
    diag = float(np.linalg.norm(gt.bounds[1] - gt.bounds[0]))
    tau = threshold_rel * diag
    ray = _intersector(gt)
    pg, fg = sample_surface(gt, n_points, seed + 2)
    ng = gt.face_normals[fg]
    comp_signed, _ = signed_distance_to(pg, ng, pred)
    comp = np.abs(comp_signed)
    lift = 1e-4 * diag
    views_g = views_seeing(pg + lift * ng, ng, gt, cameras, intersector=ray)
    pp, _ = sample_surface(pred, n_points, seed + 3)
    acc, qg, face_q = point_to_surface(pp, gt)
    nq = gt.face_normals[face_q]
    views_p = views_seeing(qg + lift * nq, nq, gt, cameras, intersector=ray)
    obs_g, obs_p = views_g > 0, views_p > 0

    def chamfer_of(mg, mp):
        if not mg.any() or not mp.any():
            return None
        return float(0.5 * (comp[mg].mean() + acc[mp].mean()) / diag)

    px = pixel_size(gt, cameras)
    kv = vertex_curvature(gt)
    radius_px = 1.0 / np.maximum(kv[gt.faces].mean(1), 1e-300) / px  # per face
    rg, rp = radius_px[fg], radius_px[face_q]
    z0, z1 = gt.bounds[0, 2], gt.bounds[1, 2]
    bands = np.linspace(z0, z1, N_BANDS + 1)
    bg = np.clip(np.searchsorted(bands, pg[:, 2], side="right") - 1, 0, N_BANDS - 1)
    bp = np.clip(np.searchsorted(bands, qg[:, 2], side="right") - 1, 0, N_BANDS - 1)

    by_height = [
        {"z_lo": float(bands[i]), "z_hi": float(bands[i + 1]),
         "unobserved_share": float((~obs_g[bg == i]).mean()) if (bg == i).any() else None,
         **_stats(bg == i, comp, comp_signed, bp == i, acc, tau, diag)}
        for i in range(N_BANDS)
    ]  # fmt: skip
    by_views = [
        {"views": f"{lo}" if lo == hi else (f"{lo}+" if hi > 10**8 else f"{lo}-{hi}"),
         **_stats((views_g >= lo) & (views_g <= hi), comp, comp_signed,
                  (views_p >= lo) & (views_p <= hi), acc, tau, diag)}
        for lo, hi in VIEW_BINS
    ]  # fmt: skip
    edges = CURVATURE_BINS_PX
    by_curv = [
        {"radius_px": f"{edges[i]:g}-{edges[i + 1]:g}",
         **_stats((rg >= edges[i]) & (rg < edges[i + 1]), comp, comp_signed,
                  (rp >= edges[i]) & (rp < edges[i + 1]), acc, tau, diag)}
        for i in range(len(edges) - 1)
    ]  # fmt: skip
    thin = rg < edges[1]
    metrics = {
        "chamfer_observed_rel": chamfer_of(obs_g, obs_p),
        "chamfer_all_rel": chamfer_of(np.ones_like(obs_g), np.ones_like(obs_p)),
        "unobserved_share": float((~obs_g).mean()),
        "thin_share": float(thin.mean()),
        "thin_recall": float((comp[thin] <= tau).mean()) if thin.any() else None,
        "signed_mean_pct": float(100 * comp_signed.mean() / diag),
        "pixel_size": px,
        "threshold": tau,
        "n_points": n_points,
        "by_height": by_height,
        "by_views": by_views,
        "by_curvature": by_curv,
    }
    vn = np.asarray(gt.vertex_normals)
    v_err, _ = signed_distance_to(np.asarray(gt.vertices), vn, pred)
    _, nearest = cKDTree(pg).query(gt.vertices)
    vertex = {"error": v_err, "views": views_g[nearest]}
    return metrics, vertex


def error_colors(error: np.ndarray, vmax: float, views: np.ndarray | None = None) -> np.ndarray:
    """``(V, 4)`` uint8 RGBA: blue inside, white on, red outside (±``vmax``); grey where
    no view sees the vertex."""
    import matplotlib

    rgba = matplotlib.colormaps["RdBu_r"](0.5 + 0.5 * np.clip(error / vmax, -1, 1))
    out = (255 * rgba).astype(np.uint8)
    if views is not None:
        out[views == 0, :3] = 150
    return out


def write_error_ply(
    path: str | Path, gt: trimesh.Trimesh, vertex: dict[str, np.ndarray], vmax: float
) -> Path:
    """GT mesh with per-vertex ``error`` (signed, scene units) and ``views`` properties
    and colours (``error_colors``), written atomically. ``trimesh.load(path,
    process=False)`` reads them back in ``metadata["_ply_raw"]["vertex"]["data"]``."""
    from tpmvs._atomic import atomic_write_bytes

    mesh = trimesh.Trimesh(gt.vertices, gt.faces, process=False)
    mesh.visual.vertex_colors = error_colors(vertex["error"], vmax, vertex["views"])
    mesh.vertex_attributes["error"] = np.asarray(vertex["error"], np.float64)
    mesh.vertex_attributes["views"] = np.asarray(vertex["views"], np.int32)
    data = trimesh.exchange.ply.export_ply(mesh, encoding="binary", include_attributes=True)
    return atomic_write_bytes(path, data)


def _below_camera(cam: Camera, target: np.ndarray, elevation_deg: float) -> Camera:
    from tpmvs.geometry import turntable_cameras

    c = -cam.R.T @ cam.t
    d = c - target
    az = np.degrees(np.arctan2(d[1], d[0]))
    dist = float(np.linalg.norm(d))
    return turntable_cameras(
        1, dist, elevation_deg, cam.K, cam.width, cam.height, target, start_deg=az
    )[0]


def render_error(
    path: str | Path,
    gt: trimesh.Trimesh,
    vertex: dict[str, np.ndarray],
    cameras: list[Camera],
    vmax: float,
    title: str = "",
) -> Path:
    """PNG of the GT surface coloured by signed error (``error_colors``) from the first
    view, the view a quarter turn on, and from 45° below; grey: seen by no view."""
    diag = float(np.linalg.norm(gt.bounds[1] - gt.bounds[0]))
    default = "signed distance to the reconstruction (red: outside, blue: inside, grey: unseen)"
    return render_colored(
        path,
        gt,
        error_colors(vertex["error"], vmax, vertex["views"]),
        cameras,
        ("RdBu_r", -100 * vmax / diag, 100 * vmax / diag, "signed error (% of diagonal)"),
        title or default,
    )


def _finer(cam: Camera, k: int) -> Camera:
    """The same view with ``k``× the pixels (pixel centres at integers, SPEC §1)."""
    if k == 1:
        return cam
    K = cam.K.copy()
    K[:2, :2] *= k
    K[:2, 2] = k * (K[:2, 2] + 0.5) - 0.5
    return Camera(K=K, R=cam.R, t=cam.t, width=cam.width * k, height=cam.height * k)


def render_colored(
    path: str | Path,
    mesh: trimesh.Trimesh,
    colors: np.ndarray,
    cameras: list[Camera],
    scale: tuple[str, float, float, str],
    title: str,
) -> Path:
    """PNG of ``mesh`` with per-vertex ``colors`` ``(N, 4)`` uint8 (shaded), from the
    first view, the view a quarter turn on, and from 45° below, with a colour bar
    ``scale = (colormap, vmin, vmax, label)``."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from tpmvs.evaluate.report import save_figure

    target = 0.5 * (mesh.bounds[0] + mesh.bounds[1])
    picks = [cameras[0], cameras[len(cameras) // 4], _below_camera(cameras[0], target, -45.0)]
    picks = [_finer(c, max(1, round(480 / c.height))) for c in picks]  # about 480 rows
    names = ["view 0", f"view {len(cameras) // 4}", "from below (45°)"]
    rgb_v = np.asarray(colors, np.float64)[:, :3] / 255
    ray = _intersector(mesh)
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.2))
    for ax, cam, name in zip(axes, picks, names, strict=True):
        H, W = cam.height, cam.width
        o, d = pixel_rays(pixel_grid(W, H).reshape(-1, 2), cam.K, cam.R, cam.t)
        o = np.broadcast_to(o, d.shape)
        img = np.ones((H * W, 3))
        tri, ri, loc = ray.intersects_id(o, d, multiple_hits=False, return_locations=True)
        if len(ri):
            bary = trimesh.triangles.points_to_barycentric(mesh.triangles[tri], loc)
            rgb = (rgb_v[mesh.faces[tri]] * bary[..., None]).sum(1)
            shade = np.abs((mesh.face_normals[tri] * d[ri]).sum(1))[:, None]
            img[ri] = rgb * (0.45 + 0.55 * shade)
        img = img.reshape(H, W, 3)
        ys, xs = np.nonzero(img.min(2) < 1)
        if len(ys):
            pad = 6
            img = img[
                max(ys.min() - pad, 0) : ys.max() + pad, max(xs.min() - pad, 0) : xs.max() + pad
            ]
        ax.imshow(np.clip(img, 0, 1))
        ax.set_title(name, fontsize=9)
        ax.axis("off")
    cmap, vmin, vmax, label = scale
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(vmin, vmax))
    fig.colorbar(sm, ax=axes, fraction=0.025, pad=0.02, label=label)
    fig.suptitle(title, fontsize=10)
    return save_figure(fig, path)


def evaluate_regions(
    pred: trimesh.Trimesh,
    gt: trimesh.Trimesh,
    cameras: list[Camera],
    eval_dir: str | Path,
    n_points: int = 50_000,
    threshold_rel: float = 0.01,
    seed: int = 0,
) -> dict[str, Any]:
    """:func:`region_metrics`, the error PLY and its render, for ``evaluate_run``.

    Returns ``{"chamfer_observed_rel": ..., "unobserved_share": ..., "regions": {...}}``
    and writes ``eval_dir/error.ply`` and ``eval_dir/error_render.png`` (colour scale
    ±0.5 % of the GT diagonal).
    """
    metrics, vertex = region_metrics(pred, gt, cameras, n_points, threshold_rel, seed)
    eval_dir = Path(eval_dir)
    diag = float(np.linalg.norm(gt.bounds[1] - gt.bounds[0]))
    vmax = 0.005 * diag
    write_error_ply(eval_dir / "error.ply", gt, vertex, vmax)
    render_error(eval_dir / "error_render.png", gt, vertex, cameras, vmax)
    return {
        "chamfer_observed_rel": metrics["chamfer_observed_rel"],
        "unobserved_share": metrics["unobserved_share"],
        "regions": metrics,
    }
