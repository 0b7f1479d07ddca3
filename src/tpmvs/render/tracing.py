"""IDR-style ray casting of an SDF inside the unit sphere (no gradients).

Sphere tracing from where the ray enters the unit sphere; rays that overshoot
(negative SDF) or run out of steps are resolved by uniform sampling up to the
sphere exit followed by secant refinement of the first sign change. Rays that
hit nothing get the point of minimum SDF met along the way (tracing positions
and samples), the ``f*`` of the silhouette loss; hits that need one (pixels
outside the mask) get a uniform search of their whole chord.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from tpmvs.fields.base import SDFField


@dataclass
class TraceConfig:
    """How hard the tracer works."""

    n_steps: int = 32
    """Sphere-tracing iterations."""
    n_samples: int = 64
    """Uniform samples of the fallback search and of the min-SDF search."""
    n_secant: int = 8
    """Secant iterations after a sign change."""
    eps: float = 5e-5
    """|SDF| below which sphere tracing has converged (normalised units)."""
    chunk: int = 65536
    """Points per field evaluation."""


@dataclass
class RayHits:
    """Result of :func:`trace_rays` (all detached).

    Attributes:
        hit: ``(B,)`` bool, the ray meets the zero level set inside the unit sphere.
        t: ``(B,)`` distance to the hit (unspecified where not hit).
        points: ``(B, 3)`` hit points (unspecified where not hit).
        min_points: ``(B, 3)`` point of minimum SDF along the ray: for misses
            (closest approach to the origin for rays that miss the sphere) and
            for hits where ``need_min`` was True; unspecified for other hits.
    """

    hit: torch.Tensor
    t: torch.Tensor
    points: torch.Tensor
    min_points: torch.Tensor


@torch.no_grad()
def eval_sdf(field: SDFField, x: torch.Tensor, chunk: int = 65536) -> torch.Tensor:
    """``(N, 3)`` -> ``(N,)`` SDF without gradients, in chunks."""
    if x.shape[0] == 0:
        return x.new_zeros(0)
    return torch.cat([field.sdf(x[i : i + chunk]) for i in range(0, x.shape[0], chunk)])


def sphere_chord(o: torch.Tensor, d: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Intersection of rays ``o + t d`` (unit ``d``) with the unit sphere.

    Returns:
        ``t_near`` (clamped at 0), ``t_far``, ``inside`` (the ray meets the sphere
        ahead of ``o``) and ``t_closest`` (closest approach to the origin), each ``(B,)``.
    """
    b = (o * d).sum(-1)
    disc = b * b - ((o * o).sum(-1) - 1.0)
    root = disc.clamp_min(0).sqrt()
    t_far = -b + root
    inside = (disc > 0) & (t_far > 0)
    return (-b - root).clamp_min(0), t_far, inside, (-b).clamp_min(0)


@torch.no_grad()
def trace_rays(
    field: SDFField,
    o: torch.Tensor,
    d: torch.Tensor,
    cfg: TraceConfig | None = None,
    need_min: torch.Tensor | None = None,
    min_for_misses: bool = True,
) -> RayHits:
    """First intersection of rays with the zero level set of ``field``.

    Args:
        field: SDF in normalised coordinates (negative inside).
        o: ``(B, 3)`` ray origins (normalised; usually outside the unit sphere).
        d: ``(B, 3)`` unit directions.
        cfg: :class:`TraceConfig`.
        need_min: ``(B,)`` bool, hits that also need the min-SDF point (a
            uniform search of their chord; misses always get theirs, for free).
        min_for_misses: accepted for callers that do not need the misses'
            min-SDF points; they cost nothing extra, so it changes nothing.

    Returns:
        :class:`RayHits`.
    """
    cfg = cfg or TraceConfig()
    B = o.shape[0]
    t_near, t_far, inside, t_close = sphere_chord(o, d)
    t = t_near.clone()
    t_lo = t_near.clone()  # last position known to be outside the surface
    # the smallest SDF met while marching: the min-SDF point of rays that miss
    # comes for free from the tracing instead of IDR's extra dense sampling
    f_min = torch.full((B,), float("inf"), device=o.device, dtype=o.dtype)
    t_min = t_close.clone()
    hit = torch.zeros(B, dtype=torch.bool, device=o.device)
    unresolved = torch.zeros_like(hit)
    active = inside.clone()
    for _ in range(cfg.n_steps):
        idx = active.nonzero().squeeze(1)
        if idx.numel() == 0:
            break
        f = eval_sdf(field, o[idx] + t[idx, None] * d[idx], cfg.chunk)
        better = f < f_min[idx]
        f_min[idx[better]], t_min[idx[better]] = f[better], t[idx[better]]
        conv = f.abs() < cfg.eps
        hit[idx[conv]] = True
        over = (f < 0) & ~conv
        unresolved[idx[over]] = True
        step = ~conv & ~over
        go = idx[step]
        t_lo[go] = t[go]
        t[go] = t[go] + f[step]
        active[idx[conv | over]] = False
        active[go[t[go] > t_far[go]]] = False
    unresolved |= active
    unresolved &= ~hit
    idx = unresolved.nonzero().squeeze(1)
    if idx.numel():
        ts, found, ts_min, fs_min = _sample_and_refine(
            field, o[idx], d[idx], t_lo[idx], t_far[idx], cfg
        )
        t[idx] = ts
        hit[idx] = found
        better = fs_min < f_min[idx]
        t_min[idx[better]] = ts_min[better]
    points = o + t[:, None] * d
    need_min = torch.zeros_like(hit) if need_min is None else need_min.clone()
    min_points = o + t_min[:, None] * d
    # hits asked for a min-SDF point need a search beyond the hit (f < 0 there)
    idx = (need_min & hit).nonzero().squeeze(1)
    if idx.numel():
        min_points[idx] = _min_sdf_point(field, o[idx], d[idx], t_near[idx], t_far[idx], cfg)
    return RayHits(hit=hit, t=t, points=points, min_points=min_points)


def _samples(t0: torch.Tensor, t1: torch.Tensor, n: int) -> torch.Tensor:
    s = torch.linspace(0, 1, n, device=t0.device, dtype=t0.dtype)
    return t0[:, None] + (t1 - t0)[:, None] * s[None]


def _sample_and_refine(field, o, d, t0, t1, cfg):
    """First sign change (+ to −) of the SDF on ``[t0, t1]``, then secant steps."""
    ts = _samples(t0, t1, cfg.n_samples)  # (M, S)
    x = o[:, None] + ts[..., None] * d[:, None]
    f = eval_sdf(field, x.reshape(-1, 3), cfg.chunk).reshape(ts.shape)
    neg = f < 0
    found = neg.any(1)
    j = torch.argmax(neg.int(), dim=1)  # first negative sample
    first = found & (j == 0)  # already inside at t0 (the sphere boundary)
    jm = (j - 1).clamp_min(0)
    ar = torch.arange(ts.shape[0], device=ts.device)
    ta, tb, fa, fb = ts[ar, jm], ts[ar, j], f[ar, jm], f[ar, j]
    for _ in range(cfg.n_secant):
        tm = ta - fa * (tb - ta) / (fb - fa).clamp_max(-1e-12)
        fm = eval_sdf(field, o + tm[:, None] * d, cfg.chunk)
        pos = fm > 0
        ta, fa = torch.where(pos, tm, ta), torch.where(pos, fm, fa)
        tb, fb = torch.where(pos, tb, tm), torch.where(pos, fb, fm)
    t_hit = ta - fa * (tb - ta) / (fb - fa).clamp_max(-1e-12)
    t_hit = torch.where(first, ts[:, 0], t_hit)
    jmin = torch.argmin(f, dim=1)
    return torch.where(found, t_hit, t1), found, ts[ar, jmin], f[ar, jmin]


def _min_sdf_point(field, o, d, t0, t1, cfg):
    ts = _samples(t0, t1, cfg.n_samples)
    x = o[:, None] + ts[..., None] * d[:, None]
    f = eval_sdf(field, x.reshape(-1, 3), cfg.chunk).reshape(ts.shape)
    j = torch.argmin(f, dim=1)
    return x[torch.arange(x.shape[0], device=x.device), j]
