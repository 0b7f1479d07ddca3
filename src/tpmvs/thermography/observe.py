"""What every view says about every vertex of a mesh: visibility, angles, Stokes.

For each vertex of a (reconstructed) mesh and each thermal view: whether the view
sees it (:func:`tpmvs.render.depth_visibility` on depth maps ray-cast from the
mesh itself), its zenith angle θ and the image azimuth φ of its normal, the
observed Stokes vector there (bilinear over the pixels inside the mask), and
whether the mirror direction of the view ray meets the object (a concavity: the
surface then reflects its own radiance, not the environment's).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import trimesh

from tpmvs.data.types import Modality
from tpmvs.errors import InputError
from tpmvs.geometry import normal_azimuth
from tpmvs.render.depth_visibility import DepthMaps, depth_visibility
from tpmvs.render.views import ViewSet
from tpmvs.simulate.raycast import MeshCaster


@dataclass
class Observations:
    """Flat list of (vertex, view) observations of a mesh.

    Attributes:
        vertex: ``(O,)`` vertex index of each observation.
        view: ``(O,)`` view index.
        theta: ``(O,)`` zenith angle, radians.
        phi: ``(O,)`` image azimuth of the vertex normal, radians in [0, π).
        stokes: ``(O, 3)`` observed image-frame Stokes (the modality's units).
        self_hit: ``(O,)`` vertex that the mirror ray of the view ray meets first
            (−1: it leaves the object and sees the environment).
        self_hit_theta: ``(O,)`` zenith angle of the mirror ray at the point it meets
            (that point sends ``ε₊ B(T') + R₊ B(T_env)`` back along it).
        n_vertices: number of mesh vertices.
        n_views: number of views.
        corners: ``(O, 3)`` vertices whose values the observation sees, with
            barycentric weights ``bary`` ``(O, 3)`` (pixel sampling: the corners of
            the triangle the pixel's ray hits; vertex sampling: the vertex itself
            with weight 1). None: ``vertex`` with weight 1.
        bary: see ``corners``.
    """

    vertex: np.ndarray
    view: np.ndarray
    theta: np.ndarray
    phi: np.ndarray
    stokes: np.ndarray
    self_hit: np.ndarray
    n_vertices: int
    n_views: int
    corners: np.ndarray | None = None
    bary: np.ndarray | None = None
    self_hit_theta: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.self_hit_theta is None:
            self.self_hit_theta = np.zeros(len(self.vertex))
        if self.corners is None:
            self.corners = np.repeat(np.asarray(self.vertex)[:, None], 3, axis=1)
            self.bary = np.zeros((len(self.vertex), 3))
            self.bary[:, 0] = 1.0

    def __len__(self) -> int:
        return len(self.vertex)

    def subset(self, keep: np.ndarray) -> Observations:
        """The observations selected by the bool or index array ``keep``."""
        return Observations(
            self.vertex[keep],
            self.view[keep],
            self.theta[keep],
            self.phi[keep],
            self.stokes[keep],
            self.self_hit[keep],
            self.n_vertices,
            self.n_views,
            self.corners[keep],
            self.bary[keep],
            self.self_hit_theta[keep],
        )

    @property
    def single(self) -> bool:
        """Every observation sees one vertex (vertex sampling)."""
        return bool(np.all(self.bary[:, 0] == 1.0))

    def views_per_vertex(self) -> np.ndarray:
        """``(V,)`` number of distinct views in which an observation involves each
        vertex (with barycentric weight above 0.05)."""
        c = self.corners[self.bary > 0.05]
        v = np.broadcast_to(self.view[:, None], self.corners.shape)[self.bary > 0.05]
        pairs = np.unique(c.astype(np.int64) * (self.n_views + 1) + v)
        return np.bincount(pairs // (self.n_views + 1), minlength=self.n_vertices)

    def stokes_poi(self) -> np.ndarray:
        """``(O, 2)``: ``s1, s2`` turned into the plane-of-incidence frame (p first),
        the inverse of :func:`tpmvs.physics.rotate_stokes` by φ."""
        c, s = np.cos(2 * self.phi), np.sin(2 * self.phi)
        s1, s2 = self.stokes[:, 1], self.stokes[:, 2]
        return np.stack([c * s1 + s * s2, -s * s1 + c * s2], -1)


def mesh_depth_maps(caster: MeshCaster, views: ViewSet, modality: Modality) -> DepthMaps:
    """Depth maps of the mesh in every view, at the image resolution, in the
    normalised units of :class:`~tpmvs.render.views.ViewSet` (``inf`` off the mesh).
    Only pixels inside (a 2-pixel dilation of) each mask are cast."""
    import cv2

    depth = np.full((views.n_views, views.height, views.width), np.inf)
    kernel = np.ones((5, 5), np.uint8)
    for i, cam in enumerate(modality.cameras):
        mask = cv2.dilate(modality.masks[i].astype(np.uint8), kernel) > 0
        rows, cols = np.nonzero(mask)
        uv1 = np.stack([cols, rows, np.ones_like(cols)], -1).astype(np.float64)
        d_cam = uv1 @ np.linalg.inv(cam.K).T
        d_world = d_cam @ cam.R
        norm = np.linalg.norm(d_world, axis=1)
        origins = np.broadcast_to(cam.center, d_world.shape)
        tri, ray, loc = caster.first_hit_ids(np.ascontiguousarray(origins), d_world / norm[:, None])
        z = (loc - cam.center) @ cam.R[2]  # camera-frame z, world units
        depth[i, rows[ray], cols[ray]] = z / views.scale
    return DepthMaps(depth=torch.as_tensor(depth), K=views.K.clone())


def _bilinear(modality: Modality, view: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, ...]:
    """Stokes at sub-pixel ``uv`` ``(O, 2)`` of ``view`` ``(O,)``, interpolated over the
    four neighbours that lie inside the mask; also the summed weight (≤ 1)."""
    H, W = modality.height, modality.width
    u0, v0 = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    fu, fv = uv[:, 0] - u0, uv[:, 1] - v0
    acc = np.zeros((len(view), 3))
    wsum = np.zeros(len(view))
    for du, dv, w in (
        (0, 0, (1 - fu) * (1 - fv)),
        (1, 0, fu * (1 - fv)),
        (0, 1, (1 - fu) * fv),
        (1, 1, fu * fv),
    ):
        uu, vv = np.clip(u0 + du, 0, W - 1), np.clip(v0 + dv, 0, H - 1)
        inside = (u0 + du >= 0) & (u0 + du < W) & (v0 + dv >= 0) & (v0 + dv < H)
        w = w * inside * modality.masks[view, vv, uu]
        acc += w[:, None] * modality.stokes[view, vv, uu]
        wsum += w
    return acc / np.maximum(wsum, 1e-12)[:, None], wsum


def observe(
    mesh: trimesh.Trimesh,
    modality: Modality,
    stokes: np.ndarray | None = None,
    mirror: bool = True,
    min_weight: float = 0.25,
    sampling: str = "pixel",
) -> Observations:
    """Every (vertex, view) pair in which a view sees a vertex of ``mesh``.

    Args:
        mesh: triangle mesh in world units (e.g. a run's ``mesh.ply``).
        modality: the thermal views (cameras, masks, ``stokes``).
        stokes: ``(N, H, W, 3)`` Stokes to sample instead of ``modality.stokes``
            (e.g. converted to radiance).
        mirror: cast the mirror ray of each observation to find self-reflections.
        min_weight: vertex sampling: drop observations whose in-mask bilinear
            weight is below this.
        sampling: ``"pixel"``: every mask pixel whose ray hits the mesh is one
            observation, at the hit point (θ from the interpolated normal there,
            the value a barycentric mix of the triangle's vertices); ``"vertex"``:
            every vertex a view sees (:func:`tpmvs.render.depth_visibility`), its
            Stokes interpolated bilinearly from the pixels around its projection.

    Returns:
        :class:`Observations`.
    """
    if modality.stokes is None:
        raise InputError("modality", "has no Stokes images (an AoLP-only scene): no radiometry")
    if len(mesh.vertices) == 0 or len(mesh.faces) == 0:
        raise InputError("mesh", "has no vertices or faces")
    if sampling not in ("pixel", "vertex"):
        raise InputError("sampling", f"must be 'pixel' or 'vertex', got {sampling!r}")
    if sampling == "pixel":
        return _observe_pixels(
            mesh, modality, modality.stokes if stokes is None else stokes, mirror
        )
    stokes_img = modality.stokes if stokes is None else stokes
    views = ViewSet.from_modality(modality, dtype=torch.float64)
    caster = MeshCaster(mesh)
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    normals = np.asarray(mesh.vertex_normals, dtype=np.float64)
    pts = torch.as_tensor((verts - views.offset) / views.scale)
    nrm = torch.as_tensor(np.array(normals))
    maps = mesh_depth_maps(caster, views, modality)
    vis = depth_visibility(pts, views, maps, normals=nrm).numpy()
    uv_all, _ = views.project(pts)
    vi, ci = np.nonzero(vis)
    uv = uv_all.numpy()[vi, ci]
    mod = Modality(
        modality.name, modality.cameras, modality.scale_mat, modality.masks, stokes=stokes_img
    )
    s, wsum = _bilinear(mod, ci, uv)
    keep = wsum >= min_weight
    vi, ci, s = vi[keep], ci[keep], s[keep]
    centers = np.stack([c.center for c in modality.cameras])
    to_cam = centers[ci] - verts[vi]
    to_cam /= np.linalg.norm(to_cam, axis=1, keepdims=True)
    n = normals[vi]
    theta = np.arccos(np.clip((n * to_cam).sum(1), -1.0, 1.0))
    R = np.stack([c.R for c in modality.cameras])
    n_cam = np.einsum("oij,oj->oi", R[ci], n)
    phi = np.asarray(normal_azimuth(n_cam), dtype=np.float64)
    hit, hit_th = _self_hits(caster, verts[vi], n, -to_cam, mirror)
    return Observations(
        vi, ci, theta, phi, s, hit, len(verts), modality.n_views, self_hit_theta=hit_th
    )


def _self_hits(
    caster: MeshCaster, points: np.ndarray, n: np.ndarray, d: np.ndarray, cast: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """``(O,)`` nearest vertex of the first mesh hit of the mirror rays of view rays
    ``d`` at ``points`` with normals ``n`` (−1: no hit), and the mirror ray's zenith
    angle there. Hits within a few edges of the start are its own facets at grazing
    angles, not a reflection: ignored."""
    mesh = caster.mesh
    verts = np.asarray(mesh.vertices)
    out = np.full(len(points), -1, dtype=np.int64)
    th = np.zeros(len(points))
    if len(points) == 0 or not cast:
        return out, th
    m = d - 2 * (d * n).sum(1, keepdims=True) * n
    scale = float(np.abs(verts).max()) + 1e-12
    tri, ray, loc = caster.first_hit_ids(np.ascontiguousarray(points + 1e-4 * scale * n), m)
    far = np.linalg.norm(loc - points[ray], axis=1) > 4 * float(mesh.edges_unique_length.mean())
    tri, ray, loc = tri[far], ray[far], loc[far]
    corners = np.asarray(mesh.faces)[tri]
    near = np.linalg.norm(verts[corners] - loc[:, None], axis=2).argmin(1)
    out[ray] = corners[np.arange(len(tri)), near]
    bary = np.clip(trimesh.triangles.points_to_barycentric(mesh.triangles[tri], loc), 0, None)
    nh = (np.asarray(mesh.vertex_normals)[corners] * bary[..., None]).sum(1)
    nh /= np.maximum(np.linalg.norm(nh, axis=1, keepdims=True), 1e-12)
    mm = m[ray] / np.linalg.norm(m[ray], axis=1, keepdims=True)
    th[ray] = np.arccos(np.clip(np.abs((nh * mm).sum(1)), 0.0, 1.0))
    return out, th


def _observe_pixels(
    mesh: trimesh.Trimesh, modality: Modality, stokes: np.ndarray, mirror: bool
) -> Observations:
    """Pixel sampling (see :func:`observe`): one observation per mask pixel whose ray
    hits the mesh first at a triangle facing the camera."""
    caster = MeshCaster(mesh)
    faces = np.asarray(mesh.faces)
    vn = np.asarray(mesh.vertex_normals, dtype=np.float64)
    parts: dict[str, list] = {
        k: [] for k in ("v", "c", "th", "phi", "s", "corn", "bary", "p", "n", "d")
    }
    for i, cam in enumerate(modality.cameras):
        rows, cols = np.nonzero(modality.masks[i])
        uv1 = np.stack([cols, rows, np.ones_like(cols)], -1).astype(np.float64)
        d = (uv1 @ np.linalg.inv(cam.K).T) @ cam.R
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        o = np.ascontiguousarray(np.broadcast_to(cam.center, d.shape))
        tri, ray, loc = caster.first_hit_ids(o, d)
        if len(ray) == 0:
            continue
        corn = faces[tri]
        bary = trimesh.triangles.points_to_barycentric(mesh.triangles[tri], loc)
        bary = np.clip(bary, 0.0, None)
        bary /= bary.sum(1, keepdims=True)
        n = (vn[corn] * bary[..., None]).sum(1)
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        dr = d[ray]
        front = (n * dr).sum(1) < 0  # the interpolated normal faces the camera
        tri, ray, loc, corn, bary, n, dr = (a[front] for a in (tri, ray, loc, corn, bary, n, dr))
        theta = np.arccos(np.clip(-(n * dr).sum(1), -1.0, 1.0))
        phi = np.asarray(normal_azimuth(n @ cam.R.T), dtype=np.float64)
        parts["v"].append(corn[np.arange(len(tri)), bary.argmax(1)])
        parts["c"].append(np.full(len(tri), i))
        parts["th"].append(theta)
        parts["phi"].append(phi)
        parts["s"].append(np.asarray(stokes[i, rows[ray], cols[ray]], dtype=np.float64))
        parts["corn"].append(corn)
        parts["bary"].append(bary)
        parts["p"].append(loc)
        parts["n"].append(n)
        parts["d"].append(dr)
    if not parts["v"]:
        raise InputError("mesh", "no mask pixel's ray hits the mesh: wrong mesh for this scene?")
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    hit, hit_th = _self_hits(caster, cat["p"], cat["n"], cat["d"], mirror)
    return Observations(
        cat["v"],
        cat["c"],
        cat["th"],
        cat["phi"],
        cat["s"],
        hit,
        len(mesh.vertices),
        modality.n_views,
        cat["corn"],
        cat["bary"],
        hit_th,
    )
