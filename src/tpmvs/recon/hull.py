"""The silhouettes' visual hull as a signed distance grid: a start for training.

A field that starts as a sphere must *grow* into every part that sticks out of
it (a bottle's neck, a rod, a fin) before the data term can shape it, and 480
steps are not always enough (``benchmarks/results/suite.md``). The visual hull
is the largest shape the masks allow; it holds every thin part that any
silhouette shows, and training then only has to carve concavities.

Per view, the mask's signed 2D distance (pixels, negative inside, measured
from pixel edges) scaled by ``depth / f`` is the distance of a 3D point to the
view's silhouette cone, across the ray. The intersection of the cones is
their maximum; that is :func:`hull_sdf_grid`, sampled on a dense grid over
``[-bound, bound]³`` and capped by the unit sphere (the object lies inside it,
SPEC §1). Views a point projects out of do not constrain it.

As a start for ``fast`` it was measured worse than the sphere (spot 1.5x, the
spindle's cone above its base kept: ``benchmarks/results/suite.md``); it stays an
option (``--set field.grid_options.init=hull``) and a tool.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy import ndimage

from tpmvs.polarimetry.mask import DEFAULT_LEVEL
from tpmvs.render.views import ViewSet


def mask_signed_distance(mask: np.ndarray) -> np.ndarray:
    """``(H, W)`` signed distance in pixels to the boundary of a bool ``mask``.

    Negative inside; the boundary is the pixel edge, so a one-pixel line reads −0.5
    at its centre and a background pixel next to the mask +0.5.
    """
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return np.full(mask.shape, np.inf, dtype=np.float32)
    if mask.all():
        return np.full(mask.shape, -np.inf, dtype=np.float32)
    outside = ndimage.distance_transform_edt(~mask)  # distance to the nearest mask pixel
    inside = ndimage.distance_transform_edt(mask)  # distance to the nearest background pixel
    return np.where(mask, 0.5 - inside, outside - 0.5).astype(np.float32)


@torch.no_grad()
def hull_sdf(
    points: torch.Tensor, views: ViewSet, margin_px: float = 1.0, maps: torch.Tensor | None = None
) -> torch.Tensor:
    """Visual-hull signed distance ``(M,)`` (normalised units) at ``(M, 3)`` points.

    Args:
        points: normalised points.
        views: cameras and masks.
        margin_px: grow every silhouette by this many pixels (thin parts narrower
            than the grid the result is sampled on survive; training carves it).
        maps: precomputed ``(V, H, W, 1)`` signed distance maps (pixels).
    """
    if maps is None:
        maps = signed_distance_maps(views)
    f = 0.5 * (views.K[:, 0, 0] + views.K[:, 1, 1])  # (V,) focal length, pixels
    uv, depth = views.project(points)
    d_px = views.bilinear(maps, uv)[..., 0] - margin_px  # (M, V)
    inside = (uv[..., 0] >= 0) & (uv[..., 0] <= views.width - 1)
    inside &= (uv[..., 1] >= 0) & (uv[..., 1] <= views.height - 1) & (depth > 0)
    d = torch.where(inside & torch.isfinite(d_px), d_px * depth / f, -torch.inf)
    cone = d.max(dim=1).values  # intersection of the cones
    sphere = points.norm(dim=-1) - 1.0
    return torch.maximum(cone, sphere)


GROW_LEVEL = DEFAULT_LEVEL
"""Default of :func:`grown_masks` (``TrainConfig.mesh_hull_level``): a pixel joins a
mask if it is connected to it and shows at least this share of the object's contrast
over the room: the cut ``tpmvs ingest`` makes its masks with
(``tpmvs.polarimetry.mask.DEFAULT_LEVEL``). A pixel half covered by a thin part
shows 0.5. At 0.1 a one-pixel halo of blurred edge pixels joined too (128–131 pixels
a view on the penguin, against 15–22 at 0.3), and on a mosaic capture the looser clip let
sheets back (penguin 1.07×, ``benchmarks/results/suite.md``)."""


def grown_masks(masks: np.ndarray, s0: np.ndarray, level: float = GROW_LEVEL) -> np.ndarray:
    """``(V, H, W)`` each mask grown into the pixels connected to it (4-neighbours)
    whose intensity still shows at least ``level`` of the object's contrast.

    A mask is a cut: a part narrower than a pixel, or dim at a grazing limb, can fall
    under it over a long stretch (the spindle's 1 px rod, 36 rows of it in every view
    of a lower ring, ``benchmarks/results/suite.md``) while ``s0`` still shows it. A
    visual hull of the masks then cuts that part off. Per view the contrast is
    ``(s0 − b) / (o − b)``, with ``b`` and ``o`` the medians of ``s0`` outside and
    inside the mask, so an object colder than the room grows the same way. The
    growth never leaves the component it starts from: warm clutter that does not
    touch the object stays out. A view whose mask is empty or full, or whose two
    medians are equal, keeps its mask.

    Args:
        masks: ``(V, H, W)`` bool.
        s0: ``(V, H, W)`` intensity of the same views.
        level: share of the contrast, in (0, 1].
    """
    masks = np.asarray(masks, dtype=bool)
    s0 = np.asarray(s0, dtype=np.float64)
    out = masks.copy()
    for i, (m, img) in enumerate(zip(masks, s0)):
        if not m.any() or m.all():
            continue
        b, o = np.median(img[~m]), np.median(img[m])
        if not np.isfinite(o - b) or o == b:
            continue
        weak = ((img - b) / (o - b)) >= level
        out[i] = ndimage.binary_propagation(m, mask=weak | m)
    return out


def signed_distance_maps(views: ViewSet, masks: np.ndarray | None = None) -> torch.Tensor:
    """``(V, H, W, 1)`` :func:`mask_signed_distance` of every view's mask, or of
    ``masks`` ``(V, H, W)`` in their place (a view with an empty mask gives a large
    positive distance everywhere)."""
    masks = views.masks.cpu().numpy() if masks is None else np.asarray(masks, dtype=bool)
    big = float(views.width + views.height)
    maps = np.stack([np.clip(mask_signed_distance(m), -big, big) for m in masks])
    return torch.as_tensor(maps, dtype=views.K.dtype, device=views.K.device)[..., None]


@torch.no_grad()
def hull_sdf_grid(
    views: ViewSet, res: int = 128, bound: float = 1.0, margin_px: float = 1.0, chunk: int = 65536
) -> torch.Tensor:
    """:func:`hull_sdf` on the ``res³`` vertices of a grid over ``[-bound, bound]³``.

    Returns:
        ``(res³,)`` values, x fastest then y then z (the layout of
        :class:`tpmvs.fields.grid.GridSDF`'s tables).
    """
    maps = signed_distance_maps(views)
    axis = torch.linspace(-bound, bound, res, dtype=views.K.dtype, device=views.K.device)
    z, y, x = torch.meshgrid(axis, axis, axis, indexing="ij")
    pts = torch.stack([x, y, z], dim=-1).reshape(-1, 3)
    out = pts.norm(dim=-1) - 1.0  # outside the unit sphere the sphere is the bound
    near = (out < 2 * bound / max(res - 1, 1)).nonzero().squeeze(1)
    for i in range(0, len(near), chunk):
        j = near[i : i + chunk]
        out[j] = hull_sdf(pts[j], views, margin_px, maps)
    return out
