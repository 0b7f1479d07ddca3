"""Visibility from per-view depth maps instead of per-point shadow rays.

:func:`tpmvs.render.visibility` decides whether surface point x is seen by view
i by marching from x towards camera i: one ray march per (point, view) pair and
step. Here each view's depth map is rendered from the current field once every
``every`` steps (at a reduced resolution), and a point is visible in view i when
it projects inside image i and its mask, faces the camera, and its camera depth
is at most the depth map there plus a tolerance. Between refreshes the test is
a projection and a lookup: ``O(points × views)`` with a tiny constant, memory
independent of the number of steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from tpmvs.errors import InputError
from tpmvs.fields.base import SDFField
from tpmvs.render.tracing import TraceConfig, trace_rays
from tpmvs.render.views import ViewSet
from tpmvs.render.visibility import Projection, project_to_views


@dataclass
class DepthMaps:
    """Per-view depth maps of the current surface (normalised units).

    Attributes:
        depth: ``(V, h, w)`` camera-frame z of the first hit; ``inf`` where the ray
            misses (nothing occludes there).
        K: ``(V, 3, 3)`` intrinsics of the depth maps (scaled from the images').
    """

    depth: torch.Tensor
    K: torch.Tensor


def scale_intrinsics(K: torch.Tensor, factor: int) -> torch.Tensor:
    """Intrinsics ``(..., 3, 3)`` of an image downsampled by an integer ``factor``,
    keeping pixel centres at integer coordinates (SPEC §1): ``u' = (u + ½)/f − ½``."""
    S = torch.eye(3, dtype=K.dtype, device=K.device)
    S[0, 0] = S[1, 1] = 1.0 / factor
    S[0, 2] = S[1, 2] = 0.5 / factor - 0.5
    return S @ K


@torch.no_grad()
def render_depth_maps(
    field: SDFField,
    views: ViewSet,
    factor: int = 2,
    trace_cfg: TraceConfig | None = None,
    chunk: int = 65536,
) -> DepthMaps:
    """Render one depth map per view by tracing the pixels of its downsampled mask.

    Args:
        field: the current SDF (normalised coordinates).
        views: the cameras and masks.
        factor: integer downsampling of the depth maps relative to the images.
        trace_cfg: settings of :func:`tpmvs.render.trace_rays`.
        chunk: rays per tracer call (bounds memory).

    Returns:
        :class:`DepthMaps` of size ``(V, ceil(H/factor), ceil(W/factor))``.
    """
    if factor < 1:
        raise InputError("factor", f"must be a positive integer, got {factor}")
    # a depth pixel is traced if any image pixel under it is on the object
    small = torch.nn.functional.max_pool2d(
        views.masks[:, None].float(), factor, stride=factor, ceil_mode=True
    )[:, 0].bool()
    Ks = scale_intrinsics(views.K, factor)
    depth = torch.full(small.shape, float("inf"), dtype=views.K.dtype, device=views.K.device)
    vs, rows, cols = torch.nonzero(small, as_tuple=True)
    uv1 = torch.stack([cols, rows, torch.ones_like(cols)], -1).to(Ks.dtype)
    d_cam = torch.einsum("nij,nj->ni", torch.linalg.inv(Ks)[vs], uv1)  # camera z = 1
    d_world = torch.einsum("nji,nj->ni", views.R[vs], d_cam)
    norm = d_world.norm(dim=-1)
    dirs, origins = d_world / norm[:, None], views.centers[vs]
    z = torch.empty_like(norm)
    for s in range(0, len(dirs), chunk):
        hits = trace_rays(field, origins[s : s + chunk], dirs[s : s + chunk], trace_cfg,
                          min_for_misses=False)  # fmt: skip
        zc = hits.t / norm[s : s + chunk]  # ray distance -> camera z
        z[s : s + chunk] = torch.where(hits.hit, zc, torch.full_like(zc, float("inf")))
    depth[vs, rows, cols] = z
    return DepthMaps(depth=depth, K=Ks)


@torch.no_grad()
def depth_visibility(
    points: torch.Tensor,
    views: ViewSet,
    maps: DepthMaps,
    normals: torch.Tensor | None = None,
    eps: float = 0.01,
    eps_px: float = 1.0,
    projection: Projection | None = None,
) -> torch.Tensor:
    """``(M, V)`` bool visibility of surface points from every view.

    Args:
        points: ``(M, 3)`` normalised surface points.
        views: the cameras and masks.
        maps: depth maps of the current surface (:func:`render_depth_maps`).
        normals: ``(M, 3)`` unit outward normals; back-facing views are dropped.
        eps: depth tolerance, normalised units.
        eps_px: extra tolerance in depth-map pixel footprints at the point's depth,
            times ``1 + tan(zenith)`` where normals are given (the depth slope
            across one pixel of a tilted surface).
        projection: precomputed :func:`tpmvs.render.project_to_views` result.

    Returns:
        ``(M, V)`` bool: inside image and mask, facing the camera, and
        ``z ≤ depth(nearest depth pixel) + eps + eps_px · (1 + tan θ) · z / f``.
    """
    if points.ndim != 2 or points.shape[-1] != 3:
        raise InputError("points", f"expected shape (M, 3), got {tuple(points.shape)}")
    points = points.detach().to(views.R.dtype)
    proj = projection or project_to_views(points, views)
    vis = proj.in_view.clone()
    slope = torch.zeros_like(vis, dtype=points.dtype)
    if normals is not None:
        to_cam = views.centers[None] - points[:, None]
        cos = (to_cam * normals.detach().to(points)[:, None]).sum(-1) / to_cam.norm(dim=-1)
        vis &= cos > 0
        # depth changes by footprint · tan(zenith) across one pixel of a tilted surface
        slope = (1 - cos**2).clamp_min(0).sqrt() / cos.clamp_min(0.05)
    xc = torch.einsum("vij,mj->mvi", views.R, points) + views.t[None]  # (M, V, 3)
    z = xc[..., 2]
    uv = torch.einsum("vij,mvj->mvi", maps.K, xc)[..., :2] / z.clamp_min(1e-9)[..., None]
    h, w = maps.depth.shape[1:]
    u = uv[..., 0].round().long().clamp(0, w - 1)
    v = uv[..., 1].round().long().clamp(0, h - 1)
    vid = torch.arange(views.n_views, device=points.device).expand_as(u)
    d = maps.depth[vid, v, u]
    tol = eps + eps_px * z.clamp_min(0) / maps.K[None, :, 0, 0] * (1 + slope)
    return vis & (z <= d + tol)


class DepthVisibility:
    """Depth-map visibility whose maps are re-rendered every ``every`` steps.

    Args:
        views: the cameras and masks.
        every: steps between refreshes.
        factor: depth-map downsampling relative to the images.
        eps, eps_px: tolerances of :func:`depth_visibility`.
        trace_cfg: tracer settings for rendering the maps.
    """

    def __init__(
        self,
        views: ViewSet,
        every: int = 50,
        factor: int = 2,
        eps: float = 0.01,
        eps_px: float = 1.0,
        trace_cfg: TraceConfig | None = None,
    ) -> None:
        if every < 1:
            raise InputError("every", f"must be at least 1, got {every}")
        self.views, self.every, self.factor = views, every, factor
        self.eps, self.eps_px, self.trace_cfg = eps, eps_px, trace_cfg
        self.maps: DepthMaps | None = None
        self.last_refresh = -1
        self.n_refreshes = 0

    def refresh(self, field: SDFField, step: int = 0) -> None:
        """Re-render every depth map from the current field."""
        self.maps = render_depth_maps(field, self.views, self.factor, self.trace_cfg)
        self.last_refresh = step
        self.n_refreshes += 1

    def maybe_refresh(self, field: SDFField, step: int) -> bool:
        """Refresh when no maps exist or ``every`` steps have passed; True if it did."""
        if self.maps is None or step - self.last_refresh >= self.every:
            self.refresh(field, step)
            return True
        return False

    def __call__(
        self,
        points: torch.Tensor,
        normals: torch.Tensor | None = None,
        projection: Projection | None = None,
    ) -> torch.Tensor:
        """``(M, V)`` bool visibility (see :func:`depth_visibility`)."""
        if self.maps is None:
            raise InputError("DepthVisibility", "call refresh(field) before querying visibility")
        return depth_visibility(points, self.views, self.maps, normals, self.eps, self.eps_px,
                                projection)  # fmt: skip
