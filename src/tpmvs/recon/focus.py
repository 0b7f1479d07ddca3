"""Pixel sampling that follows the current field's misfit (``residual_fraction``).

Uniform sampling spends most of a batch where the field already agrees with the
data: on a smooth body that is most pixels. The pixels that still disagree (the
grooves of a relief, the gaps between a penguin's flipper and its body, a thin
part the field has lost) are drawn as rarely as any other, although they hold
most of the error (``benchmarks/results/confidence.md``).

Each time the depth maps of :mod:`tpmvs.render.depth_visibility` are refreshed,
:func:`residual_map` reads the surface they show and scores every depth pixel:

* a ray inside the mask that meets the surface scores the TSC residual of its
  surface point, ``Σᵢ Φᵢwᵢ(nᵀtᵢ)² / Σᵢ Φᵢwᵢ`` over the views that see it (the
  data term itself, per point, with the same reliability weights);
* a ray inside the mask that misses the surface scores 1, the largest residual
  there is (a part the field has lost);
* a pixel outside the mask scores 0.

:class:`tpmvs.recon.sampling.PixelSampler` then draws ``residual_fraction`` of
each batch in proportion to the score (importance sampling by the loss), out of
the in-mask share, so that the background keeps its pixels.

Measured on spot and grooved, it does not pay: the score finds the error, but it
finds the noisiest AoLP too (``benchmarks/results/suite.md``, fifteenth session).
"""

from __future__ import annotations

import torch

from tpmvs.fields.base import SDFField
from tpmvs.render.depth_visibility import DepthMaps, depth_visibility
from tpmvs.render.tracing import TraceConfig, trace_rays
from tpmvs.render.views import ViewSet
from tpmvs.render.visibility import project_to_views

MISS_SCORE = 1.0
"""Score of an in-mask depth pixel whose ray misses the surface: ``(nᵀt)² ≤ 1``."""


def depth_points(views: ViewSet, maps: DepthMaps) -> tuple[torch.Tensor, ...]:
    """World points of the finite depth pixels: ``(view, row, col)`` long ``(N,)`` each
    and ``(N, 3)`` points ``C + z·Rᵀ K⁻¹ (u, v, 1)``."""
    vs, rows, cols = torch.nonzero(torch.isfinite(maps.depth), as_tuple=True)
    uv1 = torch.stack([cols, rows, torch.ones_like(cols)], -1).to(maps.K.dtype)
    d_cam = torch.einsum("nij,nj->ni", torch.linalg.inv(maps.K)[vs], uv1)
    d_world = torch.einsum("nji,nj->ni", views.R[vs], d_cam)
    z = maps.depth[vs, rows, cols]
    return vs, rows, cols, views.centers[vs] + z[:, None] * d_world


def residual_map(
    field: SDFField,
    method,
    views: ViewSet,
    maps: DepthMaps,
    factor: int,
    trace_cfg: TraceConfig | None = None,
    chunk: int = 32768,
) -> torch.Tensor:
    """``(V, H, W)`` float score of every image pixel (see the module docstring).

    An image pixel takes its depth pixel's score. Where the depth pixel's ray missed,
    the image pixels under it that lie in the mask are traced themselves (a depth pixel
    on a silhouette's edge often misses while some of its image pixels do not).

    Args:
        field: the current SDF.
        method: a method with ``point_residuals`` (:class:`tpmvs.recon.methods.TSCMethod`).
        views: the cameras and masks.
        maps: the depth maps of ``field`` (:func:`tpmvs.render.depth_visibility.render_depth_maps`).
        factor: the maps' downsampling.
        trace_cfg: tracer settings for the image pixels under missed depth pixels.
        chunk: points per field evaluation (bounds memory).
    """
    dtype = views.K.dtype

    def score(x: torch.Tensor) -> torch.Tensor:
        out = []
        for s in range(0, len(x), chunk):
            xs = x[s : s + chunk]
            with torch.enable_grad():
                _, g = field.sdf_and_gradient(xs, create_graph=False)
            n = torch.nn.functional.normalize(g.detach().to(dtype), dim=1)
            proj = project_to_views(xs, views)
            vis = depth_visibility(xs, views, maps, n, projection=proj)
            out.append(method.point_residuals(n, proj, vis).to(dtype))
        return torch.cat(out) if out else x.new_zeros(0)

    small = torch.zeros(maps.depth.shape, dtype=dtype, device=maps.depth.device)
    vs, rows, cols, x = depth_points(views, maps)
    small[vs, rows, cols] = score(x)
    full = small.repeat_interleave(factor, 1).repeat_interleave(factor, 2)
    finite = torch.isfinite(maps.depth).repeat_interleave(factor, 1).repeat_interleave(factor, 2)
    H, W = views.height, views.width
    full, finite = full[:, :H, :W] * views.masks.to(dtype), finite[:, :H, :W]
    vid, r, c = torch.nonzero(views.masks & ~finite, as_tuple=True)
    if len(vid):
        o, d = views.rays(vid, torch.stack([c, r], 1).to(dtype))
        with torch.no_grad():
            hits = trace_rays(field, o, d, trace_cfg, min_for_misses=False)
        full[vid, r, c] = MISS_SCORE
        h = hits.hit
        full[vid[h], r[h], c[h]] = score(hits.points[h].detach().to(dtype))
    return full
