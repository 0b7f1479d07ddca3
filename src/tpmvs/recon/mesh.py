"""Marching cubes of the zero level set, in chunks, mapped to world units."""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
import trimesh
from tqdm import tqdm

from tpmvs.errors import InputError
from tpmvs.fields.base import SDFField
from tpmvs.recon.checkpoint import atomic_write_bytes
from tpmvs.render.tracing import eval_sdf
from tpmvs.render.views import split_scale_mat


@torch.no_grad()
def sdf_grid(
    field: SDFField,
    resolution: int,
    block: int = 32,
    device=None,
    progress: bool = False,
    clip: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> np.ndarray:
    """SDF sampled on ``resolution³`` points spanning ``[-1, 1]³`` (``[i, j, k]`` ↔ x, y, z).

    Blocks of ``block³`` points whose centre value exceeds the block's
    half-diagonal (an SDF cannot cross zero there, given ‖∇f‖ ≈ 1) are filled with
    that value instead of being evaluated: the surface is narrow, the grid not.

    ``clip``: a second signed distance (``(M, 3)`` normalised points → ``(M,)``,
    positive outside), such as the silhouettes' visual hull
    (:func:`tpmvs.recon.hull.hull_sdf`). Where the field is negative the grid holds
    ``max(f, clip)``: the field's solid intersected with the clip's. Points where the
    field is positive keep ``f``, so a field whose solid lies inside the clip's meshes
    exactly as without it.
    """
    if resolution < 8:
        raise InputError("mesh_resolution", f"must be at least 8, got {resolution}")
    dev = device or next((p.device for p in field.parameters()), torch.device("cpu"))
    axis = torch.linspace(-1, 1, resolution, device=dev)
    step = 2.0 / (resolution - 1)
    out = np.empty((resolution,) * 3, dtype=np.float32)
    starts = range(0, resolution, block)
    blocks = [(i, j, k) for i in starts for j in starts for k in starts]
    for i, j, k in tqdm(blocks, desc="mesh", disable=not progress, leave=False):
        xs, ys, zs = axis[i : i + block], axis[j : j + block], axis[k : k + block]
        c = torch.stack([xs.mean(), ys.mean(), zs.mean()])[None]
        half = 0.5 * step * np.sqrt(len(xs) ** 2 + len(ys) ** 2 + len(zs) ** 2)
        fc = float(eval_sdf(field, c)[0])
        far = 1.5 * half + 2 * step  # beyond this an SDF keeps its sign over the block
        pts = None
        if abs(fc) > far:
            f = torch.full((len(xs) * len(ys) * len(zs),), fc, device=dev)
        else:
            pts = torch.stack(torch.meshgrid(xs, ys, zs, indexing="ij"), -1).reshape(-1, 3)
            f = eval_sdf(field, pts)
        if clip is not None and fc < far and not float(clip(c)[0]) < -far:
            if pts is None:
                pts = torch.stack(torch.meshgrid(xs, ys, zs, indexing="ij"), -1).reshape(-1, 3)
            neg = torch.nonzero(f < 0)[:, 0]
            if len(neg):
                f[neg] = torch.maximum(f[neg], clip(pts[neg]).to(f))
        out[i : i + block, j : j + block, k : k + block] = (
            f.reshape(len(xs), len(ys), len(zs)).cpu().numpy()
        )
    return out


def extract_mesh(
    field: SDFField,
    scale_mat: np.ndarray,
    resolution: int = 256,
    largest_component: bool = True,
    progress: bool = False,
    component_share: float = 1.0,
    silhouettes: tuple | None = None,
    clip: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> trimesh.Trimesh:
    """Zero level set of ``field`` as a mesh in **world units**.

    Args:
        field: SDF in normalised coordinates.
        scale_mat: ``(4, 4)`` with ``x_world = scale_mat @ x_normalized``.
        resolution: grid points per axis over ``[-1, 1]³``.
        largest_component: keep only the connected component with most faces.
        component_share: with ``largest_component``, also keep the components with at
            least this share of the largest one's faces (1: the largest only).
        silhouettes: ``(cameras, masks)`` in world units: with ``largest_component``,
            also keep the components that :func:`needed_components` finds the
            silhouettes need (thin parts cut from the body).
        progress: tqdm bar over grid blocks.
        clip: a signed distance in normalised coordinates whose inside the mesh is
            kept to (:func:`sdf_grid`), e.g. the silhouettes' visual hull.

    Raises:
        InputError: if the field has no zero crossing inside the grid.
    """
    from skimage.measure import marching_cubes

    s, c = split_scale_mat(scale_mat)
    vol = sdf_grid(field, resolution, progress=progress, clip=clip)
    if not (vol.min() < 0 < vol.max()):
        raise InputError("field", "has no zero level set inside the unit cube: nothing to mesh")
    step = 2.0 / (resolution - 1)
    verts, faces, _, _ = marching_cubes(vol, level=0.0, spacing=(step,) * 3)
    verts = verts - 1.0  # grid index 0 ↔ coordinate -1
    mesh = trimesh.Trimesh(verts * s + c, faces, process=True)
    if largest_component and len(mesh.faces):
        parts = mesh.split(only_watertight=False)
        if len(parts) > 1:
            big = max(len(m.faces) for m in parts)
            share = [len(m.faces) >= component_share * big for m in parts]
            if silhouettes is not None:
                need = needed_components(parts, *silhouettes)
                share = [a or b for a, b in zip(share, need)]
            keep = [m for m, k in zip(parts, share) if k]
            mesh = keep[0] if len(keep) == 1 else trimesh.util.concatenate(keep)
    return mesh


def needed_components(
    parts: list[trimesh.Trimesh],
    cameras,
    masks: np.ndarray,
    min_pixels: int = 4,
    min_views: int = 2,
    min_inside: float = 0.5,
    stride: int = 1,
) -> list[bool]:
    """Which components of a split mesh the silhouettes need, besides the largest.

    A component is needed where it alone covers mask pixels: in at least ``min_views``
    views, at least ``min_pixels`` mask pixels whose ray hits it and misses the
    largest component. And it must lie inside the masks: averaged over the views, at
    least ``min_inside`` of its vertices project into the masks (dilated by one
    pixel). A rod that the field cut from its body is needed (it covers its own
    silhouette); a shell enclosed by the body, a blob hidden behind it, a floater
    outside the masks and a sheet beside a thin part that only some views see in
    front of it are not. The largest component is always needed.

    On the suite's spindle, the rod cut from the base had 0.76 of its vertices inside
    the masks; two sheets beside its top 0.16 and 0.09, and the misshapen blob above
    the bottle's neck 0.37 (``benchmarks/results/suite.md``).

    Args:
        parts: the components (world units), as :meth:`trimesh.Trimesh.split` gives.
        cameras: one camera (``K``, ``R``, ``t``, world to camera) per mask.
        masks: ``(V, H, W)`` bool object masks.
        stride: every ``stride``-th pixel in both directions is cast (the counts are of
            cast pixels).
    """
    from scipy.ndimage import binary_dilation

    from tpmvs.geometry import pixel_rays, project

    sizes = [len(m.faces) for m in parts]
    main = int(np.argmax(sizes))
    need = [i == main for i in range(len(parts))]
    if len(parts) < 2:
        return need
    whole = trimesh.util.concatenate(parts)
    owner = np.repeat(np.arange(len(parts)), sizes)  # face → component
    body = parts[main]
    views_hit = np.zeros(len(parts), dtype=int)
    inside = np.zeros(len(parts))
    for cam, mask in zip(cameras, np.asarray(masks, bool)):
        grown = binary_dilation(mask)
        K, R, t = (np.asarray(a, dtype=np.float64) for a in (cam.K, cam.R, cam.t))
        for i, part in enumerate(parts):
            if i == main:  # always kept; its vertices are most of the mesh's
                continue
            uv, depth = project(part.vertices, K, R, t)
            ok = depth > 0
            u, v = np.round(uv[ok]).astype(int).T
            ok[ok] = (u >= 0) & (u < mask.shape[1]) & (v >= 0) & (v < mask.shape[0])
            u, v = np.round(uv[ok]).astype(int).T
            ok[ok] = grown[v, u]
            inside[i] += ok.mean() / len(masks)
        ys, xs = np.nonzero(mask[::stride, ::stride])
        if len(ys) == 0:
            continue
        uv = np.stack([xs * stride, ys * stride], 1).astype(np.float64)
        o, d = pixel_rays(uv, np.asarray(cam.K), np.asarray(cam.R), np.asarray(cam.t))
        tri = whole.ray.intersects_first(o, d)
        on_body = body.ray.intersects_any(o, d)
        alone = (tri >= 0) & ~on_body
        counts = np.bincount(owner[tri[alone]], minlength=len(parts))
        views_hit += counts >= min_pixels
    return [
        bool(n or (h >= min_views and f >= min_inside)) for n, h, f in zip(need, views_hit, inside)
    ]


def write_mesh(mesh: trimesh.Trimesh, path: Path | str) -> None:
    """Write a PLY atomically."""
    buf = io.BytesIO()
    mesh.export(buf, file_type="ply")
    atomic_write_bytes(Path(path), buf.getvalue())
