"""Normal maps: the field's surface normal at the first hit of every pixel."""

from __future__ import annotations

import numpy as np
import torch
from tqdm import tqdm

from tpmvs.fields.base import SDFField
from tpmvs.render.tracing import TraceConfig, trace_rays
from tpmvs.render.views import ViewSet


def surface_normals(field: SDFField, x: torch.Tensor, chunk: int = 32768) -> torch.Tensor:
    """Unit outward normals ``∇f/‖∇f‖`` at ``(M, 3)`` points, detached."""
    out = []
    for i in range(0, x.shape[0], chunk):
        _, g = field.sdf_and_gradient(x[i : i + chunk].detach(), create_graph=False)
        out.append(torch.nn.functional.normalize(g.detach(), dim=1))
    return torch.cat(out) if out else x.new_zeros((0, 3))


def render_normal_maps(
    field: SDFField,
    views: ViewSet,
    trace: TraceConfig | None = None,
    only_mask: bool = False,
    progress: bool = True,
) -> np.ndarray:
    """World-frame unit normals seen by every view.

    Args:
        field: SDF in normalised coordinates (normals are the same in world units
            because ``scale_mat`` is an isotropic scale).
        views: the cameras.
        trace: tracer settings.
        only_mask: trace only the pixels inside each view's mask.
        progress: show a tqdm bar over views.

    Returns:
        ``(V, H, W, 3)`` float32, NaN where the ray misses (the format of
        ``gt/thermal_normals``).
    """
    H, W = views.height, views.width
    device = views.K.device
    v, u = torch.meshgrid(
        torch.arange(H, device=device), torch.arange(W, device=device), indexing="ij"
    )
    uv = torch.stack([u, v], -1).reshape(-1, 2).to(views.K.dtype)
    out = np.full((views.n_views, H, W, 3), np.nan, dtype=np.float32)
    for i in tqdm(range(views.n_views), desc="normal maps", disable=not progress, leave=False):
        sel = (
            views.masks[i].reshape(-1)
            if only_mask
            else torch.ones(H * W, dtype=torch.bool, device=device)
        )
        idx = sel.nonzero().squeeze(1)
        o, d = views.rays(torch.full_like(idx, i), uv[idx])
        hits = trace_rays(field, o, d, trace, min_for_misses=False)
        n = surface_normals(field, hits.points[hits.hit])
        flat = out[i].reshape(-1, 3)
        flat[idx[hits.hit].cpu().numpy()] = n.cpu().numpy()
    return out
