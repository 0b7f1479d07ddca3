"""Depth from polarization across views: a plane sweep on full normals.

TSC (the paper's data term) compares a point's normal with the AoLP of every view
that sees it; it turns normals but does not say *where* along a ray the surface
is. On a sphere it cannot: every point of a camera ray, taken as the surface, is
consistent with the AoLP of every view (the AoLP fields of a sphere are radial
around its projected centre in every image). So a concavity that no silhouette
reaches (a cup's inside, a groove, the gap between fins) stays filled.

The DoLP adds the zenith. With the room's radiance ``B_env`` read off the
background, ``|s12| / |s0 − B_env|`` is the DoLP of the emission alone
(``tpmvs.physics.emission``: ``s1 ∝ (ε_p − ε_s)(B − B_env)`` and
``s0 − B_env = ε̄ (B − B_env)``), and :func:`~tpmvs.physics.emission.
emission_zenith_from_dolp` turns it into θ for a given η. With the AoLP this is a
full normal per pixel, up to the π ambiguity of the azimuth (two candidates).

The sweep: for a pixel of a reference view, walk along its ray; at each depth,
project the point into the neighbouring views and compare their normal
candidates with the reference pixel's (the smaller angle of the candidate pairs,
capped so that a view that sees another surface costs a bounded amount). The
true surface point is the depth where the views agree. Depth maps of all views
are then fused: a point is kept when other views' depth maps put the surface at
the same place (the usual multi-view check). The kept points say where the
surface is, also inside concavities; the trainer's ``carve`` term uses them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from tpmvs.errors import InputError
from tpmvs.render.tracing import sphere_chord
from tpmvs.render.views import ViewSet


def emission_dolp(stokes: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, float]:
    """DoLP of the emitted part ``|s12| / |s0 − B_env|`` and the room's radiance ``B_env``.

    ``B_env`` is the median ``s0`` of the finite background pixels of all views (the
    room seen past the object). Pixels within 1 % of ``B_env`` (no contrast) read 0.

    Args:
        stokes: ``(V, H, W, 3)`` linear Stokes images.
        masks: ``(V, H, W)`` bool object masks.
    """
    stokes = np.asarray(stokes, dtype=np.float64)
    masks = np.asarray(masks, dtype=bool)
    if stokes.ndim != 4 or stokes.shape[-1] != 3 or stokes.shape[:3] != masks.shape:
        raise InputError(
            "stokes", f"need (V, H, W, 3) beside masks {masks.shape}, got {stokes.shape}"
        )
    if masks.all() or not masks.any():
        raise InputError("masks", "need object and background pixels to read the room's radiance")
    bad = [v for v in range(len(masks)) if not np.isfinite(stokes[v][masks[v]]).all()]
    if bad:
        raise InputError("stokes", f"non-finite Stokes values inside the mask of view(s) {bad}")
    s0 = stokes[..., 0]
    room = s0[~masks]
    room = room[np.isfinite(room)]  # a dead pixel of the background says nothing
    if room.size == 0:
        raise InputError("stokes", "no finite s0 in the background to read the room's radiance")
    b_env = float(np.median(room))
    contrast = np.abs(s0 - b_env)
    s12 = np.hypot(stokes[..., 1], stokes[..., 2])
    ok = contrast > 0.01 * max(abs(b_env), 1e-12)
    return np.where(ok, s12 / np.where(ok, contrast, 1.0), 0.0), b_env


def normal_candidates(views: ViewSet, aolp: torch.Tensor, zenith: torch.Tensor) -> torch.Tensor:
    """``(V, H, W, 6)`` the two world normals of every pixel (azimuth φ and φ + π).

    The normal ``n`` is perpendicular to the AoLP tangent ``t = sin φ r₁ − cos φ r₂``
    and makes the angle θ with the reversed viewing ray of its pixel.
    """
    V, H, W = aolp.shape
    dev, dt = aolp.device, views.K.dtype
    vv, uu = torch.meshgrid(
        torch.arange(H, device=dev, dtype=dt), torch.arange(W, device=dev, dtype=dt), indexing="ij"
    )
    pix = torch.stack([uu, vv, torch.ones_like(uu)], -1)
    ray = torch.nn.functional.normalize(torch.einsum("vij,hwj->vhwi", views.K_inv, pix), dim=-1)
    phi, th = aolp.to(dt), zenith.to(dt)
    zero = torch.zeros_like(phi)
    t = torch.stack([torch.sin(phi), -torch.cos(phi), zero], -1)
    r = torch.nn.functional.normalize(ray - (ray * t).sum(-1, keepdim=True) * t, dim=-1)
    a = torch.stack([torch.cos(phi), torch.sin(phi), zero], -1)
    a = torch.nn.functional.normalize(a - (a * r).sum(-1, keepdim=True) * r, dim=-1)
    c, s = torch.cos(th)[..., None], torch.sin(th)[..., None]
    n1 = torch.einsum("vji,vhwj->vhwi", views.R, -c * r + s * a)
    n2 = torch.einsum("vji,vhwj->vhwi", views.R, -c * r - s * a)
    return torch.cat([n1, n2], -1)


def neighbours(views: ViewSet, count: int, min_sep_deg: float = 0.0) -> torch.Tensor:
    """``(V, count)`` for every view the views whose directions to the origin are closest,
    nearest first.

    ``min_sep_deg``: a view closer than this to the reference or to a neighbour already
    taken is passed over (while enough views remain), so that a denser capture keeps the
    baseline of a sparser one. With 48 views on a ring the 6 nearest span ±22.5° of
    turntable angle, and the sweep's depths got worse than with 24 (finned: median
    distance 0.66 → 1.50 px, more than 3 px outside 8 → 24 %); 24 views (one ring or
    two) are 14° or more apart, and 10° keeps their neighbours as they were.
    """
    d = torch.nn.functional.normalize(views.centers, dim=1)
    cos = d @ d.T
    cos.fill_diagonal_(-2.0)
    count = min(count, views.n_views - 1)
    nearest = torch.topk(cos, count, dim=1).indices
    if not min_sep_deg > 0:
        return nearest
    order = torch.argsort(cos, dim=1, descending=True)[:, : views.n_views - 1]
    lim = float(np.cos(np.radians(min_sep_deg)))
    out = []
    for v in range(views.n_views):
        taken = [v]
        for j in order[v].tolist():
            if len(taken) == count + 1:
                break
            if all(float(d[j] @ d[k]) < lim for k in taken):
                taken.append(j)
        rest = [j for j in order[v].tolist() if j not in taken]  # too few far enough apart
        pick = taken[1:] + rest[: count + 1 - len(taken)]
        # the nearest views already far enough apart: the same list, in the same order
        out.append(nearest[v].tolist() if set(pick) == set(nearest[v].tolist()) else pick)
    return torch.tensor(out, dtype=torch.long, device=views.centers.device)


@dataclass
class SweepConfig:
    """Options of :func:`depth_maps` and :func:`fuse`."""

    eta: float = 1.5
    """Refractive index for the DoLP → zenith inversion."""
    neighbours: int = 6
    """Views compared with each reference view."""
    min_sep_deg: float = 0.0
    """Neighbours at least this far apart in direction, and from the reference
    (:func:`neighbours`); 0: the nearest ``neighbours`` views."""
    stride: int = 2
    """Every ``stride``-th pixel (in both directions) of a mask gets a depth."""
    samples: int = 96
    """Coarse depths per ray (between the unit sphere's entry and exit)."""
    refine: int = 24
    """Fine depths around the best coarse one."""
    cap_deg: float = 30.0
    """A neighbour view costs at most this (it may see another surface)."""
    occluded_deg: float = 0.0
    """Neighbours that cost this or more are taken to see a wall in front of the point and
    are left out of its mean, if ``min_views`` remain (else the depth costs ``cap_deg``).
    A neighbour that sees no object there still counts (with ``cap_deg``): that depth is
    free space. 0: every neighbour counts. Inside a concavity some neighbours always see
    a wall; with all of them in the mean, one such view (``cap_deg`` / 6 = 5°) pushes the
    true depth over ``max_cost_deg``, and the gaps between finned's fins kept no point."""
    min_views: int = 3
    """With ``occluded_deg``: neighbours that must remain in a depth's mean."""
    mask_level: float = 0.99
    """A neighbour sees the object at a depth where its bilinear mask there exceeds this
    (at or below it, the depth is off its silhouette: free space, costing ``cap_deg``).
    With ``occluded_deg`` = 20, 0.01 (a depth within a pixel of the silhouette is
    inside) is better: with 0.99 a true depth on a neighbour's limb falls a fraction of
    a pixel outside and costs 30°. With a second ring below the first, the underside
    lies on the upper views' limb; its front cost 15° where the far side cost 1°, and
    the far side's free segments dented the sphere's underside (two rings: 0.235 →
    0.070 % observed with 0.01; ``benchmarks/results/suite.md``, tenth session).
    Without ``occluded_deg`` the limb's wrong normals then count in the mean instead,
    and 0.4 % of a sphere's points lie on its far side (``tests/test_polsweep.py``)."""
    max_cost_deg: float = 5.0
    """A depth whose mean cost is above this is dropped (8° kept 3× the points that lie
    over 3 px inside the object, on grooved)."""
    slack_deg: float = 2.0
    """A ray's depth is the best of the nearest samples within this of its lowest cost
    (the first surface along the ray, not the far side of a convex object)."""
    tol_px: float = 2.0
    """Fusion: depths that agree within this many pixels (at their depth)."""
    min_agree: int = 3
    """Fusion: other views whose depth maps must agree."""
    free_views: int = 0
    """Fusion: a point that lies in front of the depths of ``free_views`` or more other
    views, in the cells around its projection there (by more than ``tol_px``), is dropped:
    those views see through it to a surface behind, so it sits in free space. 0: off."""
    hull_px: float = 0.0
    """Fusion: a point that projects more than this many pixels outside any view's mask
    is dropped (:func:`outside_hull`). The object lies inside every silhouette, so such
    a point is that far off the surface whatever its views agreed on. 0: off."""
    chunk: int = 2048


def depth_maps(
    views: ViewSet, normals: torch.Tensor, cfg: SweepConfig, progress=None
) -> list[dict[str, torch.Tensor]]:
    """Per view: ``uv`` ``(P, 2)``, ``depth`` (ray length, normalised units) and
    ``cost`` (mean capped angle, degrees) of every ``stride``-th mask pixel."""
    nb = neighbours(views, cfg.neighbours, cfg.min_sep_deg)
    maps = torch.cat([normals, views.masks[..., None].to(normals.dtype)], -1)
    out = []
    for ref in range(views.n_views):
        ys, xs = torch.nonzero(views.masks[ref], as_tuple=True)
        keep = (ys % cfg.stride == 0) & (xs % cfg.stride == 0)
        uv = torch.stack([xs[keep], ys[keep]], 1).to(views.K.dtype)
        iy, ix = ys[keep], xs[keep]
        depth = torch.empty(len(uv), dtype=views.K.dtype, device=uv.device)
        cost = torch.empty_like(depth)
        for s in range(0, len(uv), cfg.chunk):
            sl = slice(s, s + cfg.chunk)
            nref = normals[ref, iy[sl], ix[sl]]
            depth[sl], cost[sl] = _sweep(views, maps, ref, nb[ref], uv[sl], nref, cfg)
        out.append({"uv": uv, "depth": depth, "cost": cost})
        if progress is not None:
            progress(ref)
    return out


def _view_mean(e: torch.Tensor, inside: torch.Tensor, cfg: SweepConfig) -> torch.Tensor:
    """``(M,)`` a depth's cost from its ``(M, K)`` capped angles to ``K`` neighbours
    (``inside``: the neighbour sees the object there; if not, the angle is ``cap_deg``):
    their mean, without the occluded ones when ``cfg.occluded_deg`` > 0."""
    cap = cfg.cap_deg
    e = torch.where(inside, e, torch.full_like(e, cap))
    if not cfg.occluded_deg > 0:
        return e.mean(1)
    kept = (e < cfg.occluded_deg) | ~inside  # off the silhouette: a wrong depth, not a wall
    n = kept.sum(1)
    m = (e * kept).sum(1) / n.clamp_min(1)
    return torch.where(n >= cfg.min_views, m, torch.full_like(m, cap))


def _costs(views, maps, ids, o, d, ts, nref, cfg):
    """``(B, S)`` capped angle between the reference normals and the views ``ids``,
    averaged over the views (:func:`_view_mean`)."""
    B, S = ts.shape
    x = (o[:, None] + ts[..., None] * d[:, None]).reshape(-1, 3)
    xc = torch.einsum("kij,mj->mki", views.R[ids], x) + views.t[ids][None]
    h = torch.einsum("kij,mkj->mki", views.K[ids], xc)
    uv = h[..., :2] / xc[..., 2:].clamp_min(1e-9)
    c = views.bilinear(maps, uv, ids)
    inside = (c[..., 6] > cfg.mask_level) & (xc[..., 2] > 0)
    inside &= (uv[..., 0] >= 0) & (uv[..., 0] <= views.width - 1)
    inside &= (uv[..., 1] >= 0) & (uv[..., 1] <= views.height - 1)
    n1 = torch.nn.functional.normalize(c[..., 0:3], dim=-1)
    n2 = torch.nn.functional.normalize(c[..., 3:6], dim=-1)
    best = None
    for k in (0, 3):
        r = nref[:, k : k + 3].repeat_interleave(S, 0)[:, None]
        cos = torch.maximum((n1 * r).sum(-1), (n2 * r).sum(-1)).clamp(-1, 1)
        e = _view_mean(torch.rad2deg(torch.arccos(cos)).clamp(max=cfg.cap_deg), inside, cfg)
        best = e if best is None else torch.minimum(best, e)
    return best.reshape(B, S)


def _first_basin(cost: torch.Tensor, slack: float) -> torch.Tensor:
    """``(B,)`` index of the best sample of the nearest run of samples within ``slack``
    degrees of the ray's lowest cost.

    The visible surface is the first consistent depth along the ray. On a convex object
    the far side fits the views' normals too (on the sphere, 27 % of the global minima
    lay on the back, 73 px behind the front); a free segment to such a point tunnels
    through the object and hollows it.
    """
    B, S = cost.shape
    near = cost <= cost.min(1, keepdim=True).values + slack
    k = torch.arange(S, device=cost.device).expand(B, S)
    first = torch.where(near, k, S).min(1, keepdim=True).values
    # the run ends at the first sample after ``first`` that is not near
    end = torch.where((k > first) & ~near, k, S).min(1, keepdim=True).values
    run = (k >= first) & (k < end)
    return torch.where(run, cost, torch.full_like(cost, float("inf"))).argmin(1)


def _sweep(views, maps, ref, ids, uv, nref, cfg):
    o, d = views.rays(torch.full((len(uv),), ref, device=uv.device), uv)
    t0, t1, _, _ = sphere_chord(o, d)
    lin = torch.linspace(0, 1, cfg.samples, dtype=o.dtype, device=o.device)
    ts = t0[:, None] + (t1 - t0)[:, None] * lin[None]
    cost = _costs(views, maps, ids, o, d, ts, nref, cfg)
    i = _first_basin(cost, cfg.slack_deg)
    step = (t1 - t0) / max(cfg.samples - 1, 1)
    fine = torch.linspace(-1, 1, cfg.refine, dtype=o.dtype, device=o.device)
    ts2 = ts.gather(1, i[:, None]) + step[:, None] * fine[None]
    cost2 = _costs(views, maps, ids, o, d, ts2, nref, cfg)
    j = cost2.argmin(1)
    return ts2.gather(1, j[:, None])[:, 0], cost2.gather(1, j[:, None])[:, 0]


def fuse(views: ViewSet, maps: list[dict[str, torch.Tensor]], cfg: SweepConfig) -> dict:
    """Points of the depth maps that ``min_agree`` other views' depth maps confirm.

    Returns ``points`` ``(N, 3)``, ``view`` ``(N,)`` (the reference view),
    ``depth`` ``(N,)`` and ``cost`` ``(N,)``.
    """
    V, H, W, s = views.n_views, views.height, views.width, cfg.stride
    # per view a dense (H/s, W/s) map of camera-frame z of the swept points (inf: none)
    hs, ws = (H + s - 1) // s, (W + s - 1) // s
    dev = views.K.device
    zmap = torch.full((V, hs * ws), float("inf"), dtype=views.K.dtype, device=dev)
    pts, vid, good = [], [], []
    for v, m in enumerate(maps):
        ok = m["cost"] <= cfg.max_cost_deg
        o, d = views.rays(torch.full((len(m["uv"]),), v, device=dev), m["uv"])
        x = o + m["depth"][:, None] * d
        z = (x @ views.R[v].T + views.t[v])[:, 2]
        cell = (m["uv"][:, 1].long() // s) * ws + m["uv"][:, 0].long() // s
        zmap[v, cell[ok]] = z[ok]
        pts.append(x)
        vid.append(torch.full((len(x),), v, device=dev))
        good.append(ok)
    x, vid, good = torch.cat(pts), torch.cat(vid), torch.cat(good)
    agree = torch.zeros(len(x), dtype=torch.long, device=dev)
    f = float(views.K[:, 0, 0].mean())
    nb = neighbours(views, cfg.neighbours, cfg.min_sep_deg)
    for v in range(V):
        sel = torch.nonzero((vid == v) & good)[:, 0]
        if len(sel) == 0:
            continue
        for j in nb[v].tolist():
            xc = x[sel] @ views.R[j].T + views.t[j]
            uv = (xc @ views.K[j].T)[:, :2] / xc[:, 2:].clamp_min(1e-9)
            px = torch.round(uv / s).long()
            inside = (px[:, 0] >= 0) & (px[:, 0] < ws) & (px[:, 1] >= 0) & (px[:, 1] < hs)
            cell = px[:, 1].clamp(0, hs - 1) * ws + px[:, 0].clamp(0, ws - 1)
            zj = zmap[j, cell]
            tol = cfg.tol_px * s * xc[:, 2] / f
            agree[sel] += (inside & ((zj - xc[:, 2]).abs() <= tol)).long()
    keep = good & (agree >= cfg.min_agree)
    keep &= ~_behind_others(views, x, vid, keep, cfg, f)
    if cfg.free_views > 0:
        keep &= ~_in_free_space(views, x, vid, keep, zmap, cfg, f)
    if cfg.hull_px > 0:
        keep &= ~outside_hull(views, x, cfg.hull_px)
    cost = torch.cat([m["cost"] for m in maps])
    depth = torch.cat([m["depth"] for m in maps])
    return {"points": x[keep], "view": vid[keep], "depth": depth[keep], "cost": cost[keep]}


class FreeSpace:
    """The ``carve`` term: the rays to fused points are empty up to the points.

    For every fused point ``p`` seen from camera ``o`` along ``d``, the segment from
    the unit sphere's entry to ``margin_px`` pixels (at the point's depth) in front
    of ``p`` holds no object; a field negative there is pushed up by
    ``mean(relu(−f(x)))`` at random points of random segments. A surface that is
    already right costs nothing (the points lie on it, the margin keeps noise out),
    and a filled concavity pays until it is carved.

    The points must be the first surface along their own rays: a point on the far
    side of a convex object gives a segment through it. Before :func:`_first_basin`
    and the 3×3 occlusion test of :func:`fuse`, 27 % of the sphere's points lay there
    and ``lambda_carve=200`` hollowed it (observed Chamfer 32× ``fast``'s); now none
    lies more than 5 px behind the front, and the sphere is 1.03× (``benchmarks/results/suite.md``).
    """

    def __init__(self, views: ViewSet, fused: dict, margin_px: float, seed: int = 0) -> None:
        p, v = fused["points"].to(views.K), fused["view"].to(views.K.device)
        o = views.centers[v]
        d = torch.nn.functional.normalize(p - o, dim=1)
        dist = (p - o).norm(dim=1)
        z = torch.einsum("pj,pj->p", views.R[v][:, 2], p) + views.t[v][:, 2]
        f = views.K[v][:, 0, 0]
        t0, _, _, _ = sphere_chord(o, d)
        self.p, self.px = p, z / f  # the points and one pixel at their depth (normalised)
        self.t1 = dist - margin_px * z / f
        ok = self.t1 > t0
        self.o, self.d, self.t0, self.t1 = o[ok], d[ok], t0[ok], self.t1[ok]
        self.seed = int(seed)
        self.weight = 1.0  # the trainer's factor on both terms' weights (carve_ref_points)

    def __len__(self) -> int:
        return int(self.o.shape[0])

    def sample(self, n: int, step: int) -> torch.Tensor:
        """``(n, 3)`` random points of random free segments (a function of ``step``, so a
        resumed run draws what an unbroken one would)."""
        gen = torch.Generator(device="cpu").manual_seed(self.seed * 1_000_003 + int(step))
        i = torch.randint(len(self), (n,), generator=gen).to(self.o.device)
        u = torch.rand(n, generator=gen).to(self.o)
        t = self.t0[i] + u * (self.t1[i] - self.t0[i])
        return self.o[i] + t[:, None] * self.d[i]

    def loss(self, field, n: int, step: int) -> torch.Tensor:
        """``mean(relu(−f))`` at ``n`` free-space points of iteration ``step``."""
        if len(self) == 0:
            return self.o.new_zeros(())
        return torch.relu(-field.sdf(self.sample(n, step))).mean()

    def surface_loss(
        self, field, n: int, step: int, delta_px: float = 1.0, deadzone_px: float = 0.0
    ) -> torch.Tensor:
        """Huber of ``f`` at ``n`` fused points, in units of one pixel at their depth,
        quadratic within ``delta_px``: the surface should pass through the points.

        Two-sided: it also pulls the surface out onto points outside it. On spot a few
        consistent points between the legs then grow a membrane (observed Chamfer
        1.6× worse); a one-sided pull (only points over 1 px inside) was no better
        there (1.4×) and carved the grooves less (``benchmarks/results/suite.md``).
        ``fast`` therefore pulls only early (``TrainConfig.points_until``): the surface
        goes into the grooves, and the TSC term shapes the normals afterwards.

        ``deadzone_px``: a point within this many pixels of the surface costs nothing
        (the Huber is of the distance beyond it), so only a surface far from its points
        is pulled.
        """
        if self.p.shape[0] == 0:
            return self.p.new_zeros(())
        gen = torch.Generator(device="cpu").manual_seed(self.seed * 1_000_003 + int(step) + 1)
        i = torch.randint(self.p.shape[0], (n,), generator=gen).to(self.p.device)
        r = field.sdf(self.p[i]) / self.px[i]
        if deadzone_px > 0:
            r = torch.sign(r) * torch.relu(r.abs() - deadzone_px)
        return torch.nn.functional.huber_loss(r, torch.zeros_like(r), delta=delta_px)


def zenith_maps(stokes: np.ndarray, masks: np.ndarray, eta: float) -> np.ndarray:
    """``(V, H, W)`` zenith from the emitted DoLP (:func:`emission_dolp`) for index η."""
    from tpmvs.physics.emission import emission_zenith_from_dolp

    if not eta > 1:
        raise InputError("carve_eta", f"must be > 1, got {eta!r}")
    dolp, _ = emission_dolp(stokes, masks)
    top = (eta**2 - 1) / (eta**2 + 1)  # the emission DoLP at grazing view
    return np.asarray(emission_zenith_from_dolp(np.clip(dolp, 0, 0.999 * top), eta))


def free_space(
    modality, views: ViewSet, aolp: torch.Tensor, cfg: SweepConfig, margin_px: float, seed: int = 0
) -> tuple[FreeSpace, dict]:
    """Sweep, fuse and build the :class:`FreeSpace` term of a modality with Stokes images.

    ``aolp`` is the AoLP the data term fits (after any phase flips). Returns the term
    and a small report (points swept, kept, seconds).
    """
    import time

    if modality.stokes is None:
        raise InputError(
            "lambda_carve", "lambda_carve and lambda_points need Stokes images (the DoLP)"
        )
    t = time.perf_counter()
    zen = torch.as_tensor(zenith_maps(modality.stokes, modality.masks, cfg.eta))
    normals = normal_candidates(views, aolp.to(views.K.device), zen.to(views.K.device))
    maps = depth_maps(views, normals, cfg)
    fused = fuse(views, maps, cfg)
    term = FreeSpace(views, fused, margin_px, seed)
    term.points = fused["points"].detach().cpu().double().numpy() * views.scale + views.offset
    report = {
        "swept": int(sum(len(m["depth"]) for m in maps)),
        "kept": int(fused["points"].shape[0]),
        "segments": len(term),
        "seconds": time.perf_counter() - t,
    }
    return term, report


def _cells(views: ViewSet, v: int, pts: torch.Tensor, s: int):
    """Camera-frame ``xc`` of ``pts`` in view ``v``, the flat index of their ``s``×``s``
    cell there and whether they project into the image, in front of the camera."""
    hs, ws = (views.height + s - 1) // s, (views.width + s - 1) // s
    xc = pts @ views.R[v].T + views.t[v]
    uv = (xc @ views.K[v].T)[:, :2] / xc[:, 2:].clamp_min(1e-9)
    px = torch.round(uv / s).long()
    inside = (px[:, 0] >= 0) & (px[:, 0] < ws) & (px[:, 1] >= 0) & (px[:, 1] < hs)
    inside &= xc[:, 2] > 0
    return xc, px[:, 1].clamp(0, hs - 1) * ws + px[:, 0].clamp(0, ws - 1), inside


def _in_free_space(views, x, vid, keep, zmap, cfg, f) -> torch.Tensor:
    """``(N,)`` bool: kept points that ``cfg.free_views`` or more other views see through.

    A view ``j`` sees through a point when the point projects into cells of ``j`` whose
    own depths (``zmap``: the sweep's depths under ``max_cost_deg``, the nearest of the
    3×3 cells around) all lie farther than the point by more than ``tol_px``. Between
    finned's fins a ray meets near-parallel normals from the gap's mouth down to its
    floor, and the nearest views cannot tell the depths apart; a view from the side
    sees a fin's wall behind such a point. With one view it drops most points more than
    3 px outside an object, but also a third of finned's, whose gaps then fill (2.64×
    worse; ``benchmarks/results/suite.md``, eleventh session), so it is off in ``fast``."""
    V, H, W, s = views.n_views, views.height, views.width, cfg.stride
    hs, ws = (H + s - 1) // s, (W + s - 1) // s
    count = torch.zeros(len(x), dtype=torch.long, device=x.device)
    idx = torch.nonzero(keep)[:, 0]
    pts, pv = x[idx], vid[idx]
    for j in range(V):
        xc, cell, inside = _cells(views, j, pts, s)
        own = pv == j
        near = -torch.nn.functional.max_pool2d(-zmap[j].view(1, hs, ws), 3, 1, 1).view(-1)
        tol = cfg.tol_px * s * xc[:, 2] / f
        seen_through = ~own & inside & torch.isfinite(near[cell]) & (xc[:, 2] < near[cell] - tol)
        count[idx] += seen_through.long()
    return count >= cfg.free_views


def outside_hull(views: ViewSet, x: torch.Tensor, margin_px: float) -> torch.Tensor:
    """``(N,)`` bool: points of ``x`` (normalised) that project more than ``margin_px``
    pixels outside the mask of at least one view they fall in, or lie outside the unit
    sphere: where the visual hull grown by ``margin_px``
    (:func:`tpmvs.recon.hull.hull_sdf`) is positive."""
    from tpmvs.recon.hull import hull_sdf

    if len(x) == 0:
        return torch.zeros(0, dtype=torch.bool, device=x.device)
    return hull_sdf(x, views, margin_px) > 0


def _behind_others(views, x, vid, keep, cfg, f) -> torch.Tensor:
    """``(N,)`` bool: kept points that lie behind other kept points seen in the same or an
    adjacent cell of their own view (by more than ``tol_px``). Such a point's ray would cross a
    surface the other views confirm; its free segment would tunnel through it."""
    V, H, W, s = views.n_views, views.height, views.width, cfg.stride
    hs, ws = (H + s - 1) // s, (W + s - 1) // s
    out = torch.zeros(len(x), dtype=torch.bool, device=x.device)
    pts = x[keep]
    for v in range(V):
        xc, cell, inside = _cells(views, v, pts, s)
        zbuf = torch.full((hs * ws,), float("inf"), dtype=xc.dtype, device=xc.device)
        zbuf.scatter_reduce_(0, cell[inside], xc[inside, 2], reduce="amin")
        # the nearest point of the 3×3 cells around: a far-side point whose own pixel
        # holds no front point is still caught by its neighbours' (it costs a rim of
        # points along occluding edges, which only carve less)
        zbuf = -torch.nn.functional.max_pool2d(-zbuf.view(1, hs, ws), 3, 1, 1).view(-1)
        own = vid[keep] == v
        tol = cfg.tol_px * s * xc[:, 2] / f
        behind = own & inside & (xc[:, 2] > zbuf[cell] + tol)
        idx = torch.nonzero(keep)[:, 0]
        out[idx[behind]] = True
    return out
