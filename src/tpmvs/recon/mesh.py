"""Marching cubes of the zero level set, in chunks, mapped to world units."""

from __future__ import annotations

import io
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
    field: SDFField, resolution: int, block: int = 32, device=None, progress: bool = False
) -> np.ndarray:
    """SDF sampled on ``resolution³`` points spanning ``[-1, 1]³`` (``[i, j, k]`` ↔ x, y, z).

    Blocks of ``block³`` points whose centre value exceeds the block's
    half-diagonal (an SDF cannot cross zero there, given ‖∇f‖ ≈ 1) are filled with
    that value instead of being evaluated: the surface is narrow, the grid not.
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
        if abs(fc) > 1.5 * half + 2 * step:
            out[i : i + block, j : j + block, k : k + block] = fc
            continue
        pts = torch.stack(torch.meshgrid(xs, ys, zs, indexing="ij"), -1).reshape(-1, 3)
        f = eval_sdf(field, pts).reshape(len(xs), len(ys), len(zs))
        out[i : i + block, j : j + block, k : k + block] = f.cpu().numpy()
    return out


def extract_mesh(
    field: SDFField,
    scale_mat: np.ndarray,
    resolution: int = 256,
    largest_component: bool = True,
    progress: bool = False,
    component_share: float = 1.0,
) -> trimesh.Trimesh:
    """Zero level set of ``field`` as a mesh in **world units**.

    Args:
        field: SDF in normalised coordinates.
        scale_mat: ``(4, 4)`` with ``x_world = scale_mat @ x_normalized``.
        resolution: grid points per axis over ``[-1, 1]³``.
        largest_component: keep only the connected component with most faces.
        component_share: with ``largest_component``, also keep the components with at
            least this share of the largest one's faces (1: the largest only).
        progress: tqdm bar over grid blocks.

    Raises:
        InputError: if the field has no zero crossing inside the grid.
    """
    from skimage.measure import marching_cubes

    s, c = split_scale_mat(scale_mat)
    vol = sdf_grid(field, resolution, progress=progress)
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
            keep = [m for m in parts if len(m.faces) >= component_share * big]
            mesh = keep[0] if len(keep) == 1 else trimesh.util.concatenate(keep)
    return mesh


def write_mesh(mesh: trimesh.Trimesh, path: Path | str) -> None:
    """Write a PLY atomically."""
    buf = io.BytesIO()
    mesh.export(buf, file_type="ply")
    atomic_write_bytes(Path(path), buf.getvalue())
