"""One training iteration: trace the sampled rays, build the surface, add the losses."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from tpmvs.errors import InputError
from tpmvs.fields.base import SDFField
from tpmvs.recon.config import TrainConfig
from tpmvs.recon.losses import eikonal_loss, silhouette_loss, step_schedule
from tpmvs.recon.methods import Method, PixelBatch, Surface
from tpmvs.recon.sampling import PixelSampler
from tpmvs.render.surface import differentiable_surface_points
from tpmvs.render.tracing import trace_rays
from tpmvs.render.views import ViewSet
from tpmvs.render.visibility import project_to_views, visibility


@dataclass
class Weights:
    """Schedule values at one epoch."""

    silhouette: float
    alpha: float
    eikonal: float


def schedule(cfg: TrainConfig, epoch: int) -> Weights:
    """λ₁ halved every ``silhouette_every`` epochs; α ×``alpha_factor`` every ``alpha_every``."""
    lam = step_schedule(
        cfg.lambda_silhouette, cfg.silhouette_decay, cfg.silhouette_every, epoch, None
    )
    alpha = step_schedule(cfg.alpha_init, cfg.alpha_factor, cfg.alpha_every, epoch, cfg.alpha_max)
    return Weights(silhouette=lam, alpha=alpha, eikonal=cfg.lambda_eikonal)


def points_weight(cfg: TrainConfig, progress: float) -> float:
    """``lambda_points`` at ``progress`` (share of the steps done): full, then a linear
    fall over ``points_fade`` to ``points_floor`` × full at ``points_until``, that after."""
    floor = cfg.lambda_points * cfg.points_floor
    if progress >= cfg.points_until:
        return floor
    if cfg.points_fade <= 0:
        return cfg.lambda_points
    share = min(1.0, (cfg.points_until - progress) / cfg.points_fade)
    return floor + (cfg.lambda_points - floor) * share


def make_batch(views: ViewSet, sampler: PixelSampler, n: int) -> PixelBatch:
    """Sample ``n`` pixels and their normalised rays on the views' device."""
    vid, flat = sampler.sample(n)
    dev = views.K.device
    vid, flat = vid.to(dev), flat.to(dev)
    uv = torch.stack([flat % views.width, flat // views.width], 1).to(views.K.dtype)
    o, d = views.rays(vid, uv)
    mask = views.masks.reshape(views.n_views, -1)[vid, flat]
    return PixelBatch(view_ids=vid, uv=uv, flat=flat, origins=o, dirs=d, mask=mask)


def build_surface(
    field: SDFField,
    method: Method,
    views: ViewSet,
    batch: PixelBatch,
    cfg: TrainConfig,
    depth_vis=None,
) -> Surface:
    """Trace ``batch`` and assemble the :class:`Surface` a method's loss reads."""
    hits = trace_rays(field, batch.origins, batch.dirs, cfg.trace, need_min=~batch.mask)
    obj = hits.hit & batch.mask
    sel = obj.nonzero().squeeze(1)
    if cfg.surface_points == "implicit":
        x = differentiable_surface_points(field, hits.points[sel], batch.dirs[sel])
    elif cfg.surface_points == "detached":
        x = hits.points[sel].detach()
    else:
        raise InputError(
            "surface_points", f"use 'implicit' or 'detached', got {cfg.surface_points!r}"
        )
    _, g = field.sdf_and_gradient(x, create_graph=True)
    feat = field.sdf_and_feature(x)[1] if field.feature_dim else x.new_zeros((x.shape[0], 0))
    normals = F.normalize(g, dim=1)
    miss = (~obj).nonzero().squeeze(1)
    f_min = field.sdf(hits.min_points[miss])
    f_star = f_min.new_zeros(batch.mask.shape[0]).index_copy(0, miss, f_min)
    surf = Surface(
        sel=sel, points=x, gradients=g, normals=normals, features=feat, hit=hits.hit, f_star=f_star
    )
    if method.needs_visibility:
        surf.projection = project_to_views(x, views)
        if cfg.visibility == "trace":
            surf.vis = visibility(
                field, x, normals, views, cfg.vis, surf.projection, source_view=batch.view_ids[sel]
            )
        else:
            surf.vis = depth_vis(x, normals, surf.projection)
    return surf


def training_losses(
    field: SDFField,
    method: Method,
    views: ViewSet,
    sampler: PixelSampler,
    cfg: TrainConfig,
    epoch: int,
    depth_vis=None,
    carve=None,
    step: int = 0,
    progress: float = 0.0,
) -> tuple[torch.Tensor, dict[str, float], int]:
    """Total loss of one iteration.

    Returns:
        ``total`` (scalar tensor), the named terms as floats (unweighted, plus
        ``hits``, the fraction of in-mask pixels whose ray hits), and the number
        of surface points. ``carve`` is the ``lambda_carve`` term
        (:class:`tpmvs.recon.polsweep.FreeSpace`), or None; ``step`` seeds its samples;
        ``progress`` (the share of training done) sets ``lambda_points``' schedule.
    """
    w = schedule(cfg, epoch)
    batch = make_batch(views, sampler, cfg.batch_pixels)
    surf = build_surface(field, method, views, batch, cfg, depth_vis)
    data = method.loss(batch, surf)
    out = ~(surf.hit & batch.mask)
    sil = silhouette_loss(surf.f_star[out], batch.mask[out], w.alpha, batch.mask.numel())
    n_eik = cfg.eikonal_points if cfg.eikonal_points is not None else cfg.batch_pixels
    pts = sampler.uniform_points(n_eik).to(views.K)
    _, g_u = field.sdf_and_gradient(pts, create_graph=True)
    eik = eikonal_loss(torch.cat([surf.gradients, g_u]))
    total = sum(data.values()) + w.silhouette * sil + w.eikonal * eik
    logs = {k: float(v.detach()) for k, v in data.items()}
    if cfg.lambda_tv > 0 and hasattr(field, "tv_loss"):
        tv = field.tv_loss()
        total = total + cfg.lambda_tv * tv
        logs["tv"] = float(tv.detach())
    if carve is not None and cfg.lambda_carve > 0:
        fs = carve.loss(field, cfg.carve_points, step)
        total = total + cfg.lambda_carve * carve.weight * fs
        logs["carve"] = float(fs.detach())
    lam_points = points_weight(cfg, progress)
    if carve is not None and lam_points > 0:
        on = carve.surface_loss(field, cfg.carve_points, step, deadzone_px=cfg.points_deadzone_px)
        total = total + lam_points * carve.weight * on
        logs["points"] = float(on.detach())
    logs.update(
        silhouette=float(sil.detach()), eikonal=float(eik.detach()), total=float(total.detach())
    )
    n_in = int(batch.mask.sum())
    logs["hits"] = surf.sel.numel() / max(n_in, 1)
    return total, logs, int(surf.sel.numel())
