"""The loss terms of SPEC §4, one function each, and their schedules."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F


def projected_tangents(aolp: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    """World-frame projected tangents ``t_i(φ) = sin φ r₁ − cos φ r₂`` (SPEC §1).

    Args:
        aolp: ``(P, V)`` azimuth φ (radians) observed for each point in each view.
        R: ``(V, 3, 3)`` world-to-camera rotations; ``r₁, r₂`` are rows 0 and 1.

    Returns:
        ``(P, V, 3)`` unit vectors; ``nᵀt = 0`` for the true normal ``n``.
    """
    s, c = torch.sin(aolp)[..., None], torch.cos(aolp)[..., None]
    return s * R[None, :, 0, :] - c * R[None, :, 1, :]


def tsc_loss(
    normals: torch.Tensor,
    tangents: torch.Tensor,
    vis: torch.Tensor,
    weights: torch.Tensor | None = None,
) -> torch.Tensor:
    """Tangent space consistency: mean over points of ``Σᵢ Φᵢwᵢ(nᵀtᵢ)² / Σᵢ Φᵢwᵢ``.

    Args:
        normals: ``(P, 3)`` unit normals (world frame, equal to normalised frame).
        tangents: ``(P, V, 3)`` projected tangents of each view.
        vis: ``(P, V)`` bool visibility ``Φ``.
        weights: ``(P, V)`` non-negative per-observation weights (default 1).

    Returns:
        Scalar; points seen by no view (zero total weight) are left out, and the
        loss is 0 (still attached to ``normals``) when none remains.
    """
    return weighted_view_mean(tsc_residuals(normals, tangents), vis, weights)


def tsc_residuals(normals: torch.Tensor, tangents: torch.Tensor) -> torch.Tensor:
    """``(P, V)`` the TSC residuals ``(nᵀtᵢ)²`` of ``(P, 3)`` normals against ``(P, V, 3)``
    projected tangents."""
    return torch.einsum("pc,pvc->pv", normals, tangents.to(normals.dtype)) ** 2


def emission_dolp_cos(cos_theta: torch.Tensor, eta: float) -> torch.Tensor:
    """The paper's Eq. 17 (:func:`tpmvs.physics.emission.emission_dolp`) written in
    ``cos θ``, so that its gradient stays finite at normal view (θ = 0)."""
    c = cos_theta.clamp(0.0, 1.0)
    s2 = 1 - c * c
    num = (eta - 1 / eta) ** 2 * s2
    den = 2 + 2 * eta**2 - (eta + 1 / eta) ** 2 * s2 + 4 * c * torch.sqrt(eta**2 - s2)
    return num / den


def dolp_loss(
    normals: torch.Tensor,
    to_camera: torch.Tensor,
    observed: torch.Tensor,
    vis: torch.Tensor,
    eta: float,
    weights: torch.Tensor | None = None,
    fit_gain: bool = True,
    max_zenith: float | None = None,
) -> tuple[torch.Tensor, float]:
    """Zenith term: mean over points of ``Σᵢ Φᵢwᵢ(g·D(θᵢ) − Dᵢ)² / Σᵢ Φᵢwᵢ``.

    ``θᵢ`` is the angle between the normal and the direction to camera ``i``, ``D`` the
    emission DoLP of index ``eta`` (Eq. 17) and ``Dᵢ`` the observed DoLP of the emission.

    Args:
        normals: ``(P, 3)`` unit normals.
        to_camera: ``(P, V, 3)`` unit directions from each point to each camera.
        observed: ``(P, V)`` DoLP of the emission at the point's projection.
        vis: ``(P, V)`` bool visibility ``Φ``.
        eta: refractive index of the model.
        weights: ``(P, V)`` non-negative weights (default 1).
        fit_gain: scale the model by the least-squares gain ``g`` of the batch (held
            fixed in the gradient, clipped to [¼, 4]); else ``g = 1``.
        max_zenith: observations whose zenith (at the current normal) exceeds this,
            radians, are left out; None: all count.

    Returns:
        The scalar loss (0, still attached, when no point is seen) and ``g``.
    """
    cos = torch.einsum("pc,pvc->pv", normals, to_camera.to(normals.dtype))
    if max_zenith is not None:
        vis = vis & (cos.detach() > math.cos(max_zenith))
    model = emission_dolp_cos(cos, eta)
    obs = observed.to(model.dtype)
    gain = 1.0
    if fit_gain:
        w = vis.to(model.dtype) * (1 if weights is None else weights.to(model.dtype))
        m = model.detach()
        den = float((w * m * m).sum())
        if den > 0:  # a gain outside [¼, 4] says the model is wrong, not the level
            gain = min(4.0, max(0.25, float((w * m * obs).sum()) / den))
    return weighted_view_mean((gain * model - obs) ** 2, vis, weights), gain


def weighted_view_mean(
    e: torch.Tensor, vis: torch.Tensor, weights: torch.Tensor | None = None
) -> torch.Tensor:
    """Mean over points of ``Σᵢ Φᵢwᵢeᵢ / Σᵢ Φᵢwᵢ``: the reduction of every TSC variant.

    Args:
        e: ``(P, V)`` per-observation residuals.
        vis: ``(P, V)`` bool visibility ``Φ``.
        weights: ``(P, V)`` non-negative weights (default 1).

    Returns:
        Scalar; points with zero total weight are left out, and the result is 0
        (still attached to ``e``) when none remains.
    """
    means, keep = point_view_means(e, vis, weights)
    if not bool(keep.any()):
        return e.sum() * 0.0
    return means[keep].mean()


def point_view_means(
    e: torch.Tensor, vis: torch.Tensor, weights: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per point ``Σᵢ Φᵢwᵢeᵢ / Σᵢ Φᵢwᵢ`` (``(P,)``, 0 where the total weight is 0) and
    ``(P,)`` bool: the total weight is positive."""
    w = vis.to(e.dtype)
    if weights is not None:
        w = w * weights.to(e.dtype)
    total = w.sum(1)
    keep = total > 0
    return (w * e).sum(1) / torch.where(keep, total, torch.ones_like(total)), keep


def silhouette_loss(
    f_star: torch.Tensor, in_mask: torch.Tensor, alpha: float, n_pixels: int
) -> torch.Tensor:
    """IDR mask loss ``Σ BCE(M, σ(−α f*)) / (α · n_pixels)``.

    Inside the mask ↔ negative SDF: a pixel in the mask whose ray missed pushes
    its minimum SDF ``f*`` below zero, one outside pushes it above.

    Args:
        f_star: ``(Q,)`` minimum SDF along the rays of the pixels that did not
            hit or lie outside the mask.
        in_mask: ``(Q,)`` bool mask value of those pixels.
        alpha: sharpness α.
        n_pixels: number of pixels in the batch (the normaliser).
    """
    if f_star.numel() == 0:
        return f_star.sum() * 0.0
    bce = F.binary_cross_entropy_with_logits(
        -alpha * f_star, in_mask.to(f_star.dtype), reduction="sum"
    )
    return bce / (alpha * max(int(n_pixels), 1))


def eikonal_loss(gradients: torch.Tensor) -> torch.Tensor:
    """``mean((‖∇f‖ − 1)²)`` over ``(N, 3)`` gradients."""
    if gradients.numel() == 0:
        return gradients.sum() * 0.0
    return ((gradients.norm(dim=-1) - 1.0) ** 2).mean()


def step_schedule(start: float, factor: float, every: int, epoch: int, cap: float | None) -> float:
    """``start · factor^⌊epoch / every⌋``, clipped to ``cap`` (above or below).

    Silhouette weight: ``step_schedule(50, 0.5, 10, epoch, None)``; IDR's α:
    ``step_schedule(50, 2, k, epoch, cap)``.
    """
    value = start * factor ** (epoch // max(every, 1))
    if cap is None:
        return value
    return min(value, cap) if factor >= 1 else max(value, cap)
