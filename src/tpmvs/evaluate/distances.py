"""Surface sampling, exact point-to-surface distances and the Chamfer distance.

The Chamfer distance follows SPEC §3: the mean of the two directed mean
point-to-*surface* distances (not point-to-point), in scene units. Distances are
exact closest-point distances to the triangles, found with a k-d tree over the
triangle centroids and a bound that proves no farther triangle can be closer.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from tpmvs.data.meshes import read_mesh
from tpmvs.errors import InputError


def load_mesh(path: str | Path) -> trimesh.Trimesh:
    """Read a triangle mesh (PLY, OBJ, ...) exactly as stored (no vertex merging).

    Raises:
        SceneError: if the file is missing, unreadable, or holds no triangles.
    """
    return read_mesh(path, process=False)


def _check_mesh(mesh: trimesh.Trimesh, name: str) -> None:
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(name, "must be a trimesh.Trimesh with at least one triangle")
    if mesh.area <= 0:
        raise InputError(name, "has zero surface area")


def sample_surface(mesh: trimesh.Trimesh, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Draw ``n`` points uniformly over the surface area (seeded, deterministic).

    Returns:
        ``points`` ``(n, 3)`` float64 and ``face_index`` ``(n,)`` of the triangle
        each point lies on.
    """
    _check_mesh(mesh, "mesh")
    if n < 1:
        raise InputError("n", f"must be at least 1, got {n}")
    rng = np.random.default_rng(seed)
    area = mesh.area_faces
    face = rng.choice(len(area), size=n, p=area / area.sum())
    tri = mesh.triangles[face]
    r1 = np.sqrt(rng.random(n))[:, None]
    r2 = rng.random(n)[:, None]
    points = (1 - r1) * tri[:, 0] + r1 * (1 - r2) * tri[:, 1] + r1 * r2 * tri[:, 2]
    return points, face


def closest_point_on_triangles(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> np.ndarray:
    """Closest point to ``p`` on triangle ``(a, b, c)``, all ``(..., 3)`` (Voronoi
    regions of the vertices, edges and face; degenerate triangles allowed)."""
    ab, ac, ap, bp, cp = b - a, c - a, p - a, p - b, p - c
    d1, d2 = (ab * ap).sum(-1), (ac * ap).sum(-1)
    d3, d4 = (ab * bp).sum(-1), (ac * bp).sum(-1)
    d5, d6 = (ab * cp).sum(-1), (ac * cp).sum(-1)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2

    def div(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return x / np.where(np.abs(y) > 1e-300, y, 1e-300)

    denom = va + vb + vc
    out = a + ab * div(vb, denom)[..., None] + ac * div(vc, denom)[..., None]
    # Later assignments win, so apply the regions in reverse order of precedence.
    e_bc = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
    w = div(d4 - d3, (d4 - d3) + (d5 - d6))[..., None]
    out = np.where(e_bc[..., None], b + w * (c - b), out)
    e_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    out = np.where(e_ac[..., None], a + div(d2, d2 - d6)[..., None] * ac, out)
    out = np.where(((d6 >= 0) & (d5 <= d6))[..., None], c, out)
    e_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    out = np.where(e_ab[..., None], a + div(d1, d1 - d3)[..., None] * ab, out)
    out = np.where(((d3 >= 0) & (d4 <= d3))[..., None], b, out)
    out = np.where(((d1 <= 0) & (d2 <= 0))[..., None], a, out)
    return out


def _update(
    points: np.ndarray,
    tri: np.ndarray,
    pi: np.ndarray,
    fi: np.ndarray,
    dist: np.ndarray,
    closest: np.ndarray,
    face: np.ndarray,
) -> None:
    """Test the pairs (point ``pi[j]``, triangle ``fi[j]``) and keep each point's best."""
    t = tri[fi]
    q = closest_point_on_triangles(points[pi], t[:, 0], t[:, 1], t[:, 2])
    d = np.linalg.norm(q - points[pi], axis=-1)
    order = np.lexsort((d, pi))  # by point, then distance: first of each point is its best
    first = np.ones(len(order), bool)
    first[1:] = pi[order][1:] != pi[order][:-1]
    best = order[first]
    better = d[best] < dist[pi[best]]
    j, b = pi[best][better], best[better]
    dist[j], closest[j], face[j] = d[b], q[b], fi[b]


def point_to_surface(
    points: np.ndarray, mesh: trimesh.Trimesh, k0: int = 16, budget: int = 1 << 20
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact distance from each point to the closest point of a triangle mesh.

    Each point tests its ``k`` nearest triangle centroids; it is settled once the
    k-th centroid is farther than its best distance plus the largest triangle
    radius (no untested triangle can then be closer); the others test every
    triangle whose centroid lies within that bound (a ball query).

    Args:
        points: ``(N, 3)`` query points (scene units).
        mesh: the surface.
        k0: candidates tried first.
        budget: point×candidate pairs evaluated at once (bounds memory).

    Returns:
        ``distance`` ``(N,)``, ``closest`` ``(N, 3)`` and ``face`` ``(N,)``.
    """
    _check_mesh(mesh, "mesh")
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or not np.all(np.isfinite(points)):
        raise InputError("points", f"must be a finite (N, 3) array, got shape {points.shape}")
    tri = np.asarray(mesh.triangles, dtype=np.float64)
    centroid = tri.mean(1)
    radius = np.linalg.norm(tri - centroid[:, None], axis=-1).max(1)
    rmax = radius.max()
    tree = cKDTree(centroid)
    n, nf = len(points), len(tri)
    dist, closest, face = np.full(n, np.inf), np.zeros((n, 3)), np.zeros(n, dtype=np.int64)
    # Pass 1: each point tests its k0 nearest centroids; most points settle here.
    k = min(k0, nf)
    step = max(1, budget // k)
    settled = []
    for s in range(0, n, step):
        idx = np.arange(s, min(n, s + step))
        dc, cand = tree.query(points[idx], k=k)
        dc, cand = dc.reshape(len(idx), k), cand.reshape(len(idx), k)
        # Only triangles whose bounding sphere comes closer than the best so far.
        row, col = np.nonzero(dc - radius[cand] < dist[idx, None])
        _update(points, tri, idx[row], cand[row, col], dist, closest, face)
        settled.append(np.ones(len(idx), bool) if k == nf else dc[:, -1] - rmax > dist[idx])
    pending = np.nonzero(~np.concatenate(settled))[0] if settled else np.arange(0)
    # Pass 2 (exact): a triangle holding a point closer than the best so far has
    # its centroid within best + rmax, so a ball query finds every candidate
    # without growing k towards the whole mesh for points far from the surface.
    for s in range(0, pending.size, max(1, budget // 256)):
        idx = pending[s : s + max(1, budget // 256)]
        balls = tree.query_ball_point(points[idx], r=dist[idx] + rmax)
        counts = np.fromiter((len(b) for b in balls), dtype=np.int64, count=len(idx))
        if counts.sum() == 0:
            continue
        pi = np.repeat(idx, counts)
        fi = np.concatenate([np.asarray(b, dtype=np.int64) for b in balls if len(b)])
        keep = np.linalg.norm(points[pi] - centroid[fi], axis=1) - radius[fi] < dist[pi]
        for c in range(0, int(keep.sum()), budget):
            sel = np.nonzero(keep)[0][c : c + budget]
            _update(points, tri, pi[sel], fi[sel], dist, closest, face)
    return dist, closest, face


@dataclass(frozen=True)
class ChamferResult:
    """Surface distances between a predicted and a ground-truth mesh.

    Attributes:
        chamfer: ``(accuracy + completeness) / 2``, scene units.
        chamfer_rel: ``chamfer`` / ground-truth bounding-box diagonal.
        accuracy: mean distance from predicted samples to the GT surface.
        completeness: mean distance from GT samples to the predicted surface.
        precision: fraction of predicted samples within ``threshold`` of GT.
        recall: fraction of GT samples within ``threshold`` of the prediction.
        fscore: harmonic mean of precision and recall (0 when both are 0).
        threshold: distance threshold, scene units.
        diagonal: GT bounding-box diagonal, scene units.
        n_points: samples drawn on each surface.
    """

    chamfer: float
    chamfer_rel: float
    accuracy: float
    completeness: float
    precision: float
    recall: float
    fscore: float
    threshold: float
    diagonal: float
    n_points: int

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def chamfer(
    pred_mesh: trimesh.Trimesh,
    gt_mesh: trimesh.Trimesh,
    n_points: int = 50_000,
    threshold: float | None = None,
    threshold_rel: float = 0.01,
    seed: int = 0,
) -> ChamferResult:
    """Chamfer distance and precision/recall/F-score of ``pred_mesh`` against
    ``gt_mesh`` (both in scene units, already aligned).

    Args:
        pred_mesh: reconstructed surface.
        gt_mesh: ground-truth surface; its bounding-box diagonal sets the scale.
        n_points: area-uniform samples per surface.
        threshold: F-score distance threshold in scene units; default
            ``threshold_rel`` × GT diagonal.
        threshold_rel: relative threshold used when ``threshold`` is None.
        seed: sampling seed (pred uses ``seed``, GT ``seed + 1``).
    """
    _check_mesh(pred_mesh, "pred_mesh")
    _check_mesh(gt_mesh, "gt_mesh")
    diag = float(np.linalg.norm(gt_mesh.bounds[1] - gt_mesh.bounds[0]))
    tau = threshold_rel * diag if threshold is None else float(threshold)
    if not tau > 0:
        raise InputError("threshold", f"must be positive, got {tau}")
    p_pred, _ = sample_surface(pred_mesh, n_points, seed)
    p_gt, _ = sample_surface(gt_mesh, n_points, seed + 1)
    d_acc, _, _ = point_to_surface(p_pred, gt_mesh)
    d_comp, _, _ = point_to_surface(p_gt, pred_mesh)
    acc, comp = float(d_acc.mean()), float(d_comp.mean())
    prec, rec = float((d_acc <= tau).mean()), float((d_comp <= tau).mean())
    f = 2 * prec * rec / (prec + rec) if prec + rec > 0 else 0.0
    cd = 0.5 * (acc + comp)
    return ChamferResult(cd, cd / diag, acc, comp, prec, rec, f, tau, diag, n_points)
