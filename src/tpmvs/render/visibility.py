"""Visibility of surface points from every view by tracing towards each camera.

Vectorised over points × views. A point is not seen by view i when it projects
behind the camera, outside the image or outside the mask, when its normal faces
away from the camera (it is then hidden by its own closed surface), or when a
ray marched from just above it towards the camera centre meets the surface.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from tpmvs.fields.base import SDFField
from tpmvs.render.tracing import eval_sdf, sphere_chord
from tpmvs.render.views import ViewSet


@dataclass
class VisibilityConfig:
    """Occlusion test settings (normalised units)."""

    n_steps: int = 24
    """Sphere-tracing iterations towards the camera."""
    offset: float = 1e-2
    """Start this far above the surface, along the normal."""
    eps: float = 1e-3
    """A marched SDF below this means the ray hit the surface: occluded."""
    chunk: int = 65536
    """Points per field evaluation."""


@dataclass
class Projection:
    """Where surface points land in every view.

    Attributes:
        flat: ``(M, V)`` nearest-pixel flat index ``v W + u``.
        in_view: ``(M, V)`` bool, in front of the camera, inside the image and mask.
        uv: ``(M, V, 2)`` sub-pixel coordinates (column, row), or None.
    """

    flat: torch.Tensor
    in_view: torch.Tensor
    uv: torch.Tensor | None = None


def project_to_views(points: torch.Tensor, views: ViewSet) -> Projection:
    """Project ``(M, 3)`` normalised points into every view (nearest pixel)."""
    with torch.no_grad():
        uv, depth = views.project(points.detach())
        flat, inside = views.pixel_index(uv)
        in_view = inside & (depth > 0)
        in_view &= views.lookup(views.masks, flat)
    return Projection(flat=flat, in_view=in_view, uv=uv)


@torch.no_grad()
def visibility(
    field: SDFField,
    points: torch.Tensor,
    normals: torch.Tensor,
    views: ViewSet,
    cfg: VisibilityConfig | None = None,
    projection: Projection | None = None,
    source_view: torch.Tensor | None = None,
) -> torch.Tensor:
    """Binary visibility ``Φ`` of surface points from every view.

    Args:
        field: SDF in normalised coordinates.
        points: ``(M, 3)`` surface points.
        normals: ``(M, 3)`` unit outward normals.
        views: the cameras.
        cfg: :class:`VisibilityConfig`.
        projection: precomputed :func:`project_to_views` result.
        source_view: ``(M,)`` view whose ray found each point; seen there by
            construction (no tracing needed).

    Returns:
        ``(M, V)`` bool.
    """
    cfg = cfg or VisibilityConfig()
    points, normals = points.detach(), normals.detach()
    proj = projection or project_to_views(points, views)
    to_cam = views.centers[None] - points[:, None]  # (M, V, 3)
    dist = to_cam.norm(dim=-1)
    dirs = to_cam / dist[..., None].clamp_min(1e-12)
    vis = proj.in_view & ((dirs * normals[:, None]).sum(-1) > 0)
    test = vis.clone()
    if source_view is not None:
        test[torch.arange(points.shape[0], device=points.device), source_view] = False
    mi, vi = test.nonzero(as_tuple=True)
    if mi.numel() == 0:
        return vis
    o = points[mi] + cfg.offset * normals[mi]
    d = dirs[mi, vi]
    _, t_far, _, _ = sphere_chord(o, d)
    t_max = torch.minimum(t_far.clamp_min(0), dist[mi, vi])
    blocked = _march(field, o, d, t_max, cfg)
    vis[mi[blocked], vi[blocked]] = False
    return vis


def _march(field, o, d, t_max, cfg) -> torch.Tensor:
    """Sphere-trace ``o + t d`` for ``t < t_max``; True where the surface is met."""
    t = torch.zeros_like(t_max)
    blocked = torch.zeros_like(t_max, dtype=torch.bool)
    active = t_max > 0
    for _ in range(cfg.n_steps):
        idx = active.nonzero().squeeze(1)
        if idx.numel() == 0:
            break
        f = eval_sdf(field, o[idx] + t[idx, None] * d[idx], cfg.chunk)
        hit = f < cfg.eps
        blocked[idx[hit]] = True
        t[idx] = t[idx] + f.clamp_min(cfg.eps)
        active[idx] = ~hit & (t[idx] < t_max[idx])
    return blocked
