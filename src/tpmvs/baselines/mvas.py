"""MVAS on visible-light AoLP (Cao et al., CVPR 2023), built on the main trainer.

Visible polarization mixes diffuse (AoLP = φ) and specular (AoLP = φ + π/2)
reflection, so the observed AoLP fixes the normal's azimuth only up to π/2.
MVAS's tangent space consistency accepts either: per view the residual is the
smaller of ``(nᵀ t(φ))²`` and ``(nᵀ t(φ + π/2))²``. Everything else (field,
tracer, visibility, silhouette, Eikonal, schedules) is the trainer's, shared with
the thermal method; only this data term differs.
"""

from __future__ import annotations

import torch

from tpmvs.recon.losses import projected_tangents, weighted_view_mean
from tpmvs.recon.methods import PixelBatch, Surface, TSCMethod


def ambiguous_tsc_loss(
    normals: torch.Tensor,
    aolp: torch.Tensor,
    R: torch.Tensor,
    vis: torch.Tensor,
    weights: torch.Tensor | None = None,
) -> torch.Tensor:
    """π/2-ambiguous TSC: mean over points of ``Σᵢ Φᵢwᵢ eᵢ / Σᵢ Φᵢwᵢ`` with
    ``eᵢ = min((nᵀ tᵢ(φᵢ))², (nᵀ tᵢ(φᵢ + π/2))²)``.

    Args:
        normals: ``(P, 3)`` unit normals (world frame = normalised frame).
        aolp: ``(P, V)`` observed AoLP φ of each point in each view, radians.
        R: ``(V, 3, 3)`` world-to-camera rotations.
        vis: ``(P, V)`` bool visibility ``Φ``.
        weights: ``(P, V)`` optional non-negative weights.

    Returns:
        Scalar; 0 (attached to ``normals``) when no point is seen by any view.
    """
    t0 = projected_tangents(aolp, R).to(normals.dtype)
    t1 = projected_tangents(aolp + torch.pi / 2, R).to(normals.dtype)
    e0 = torch.einsum("pc,pvc->pv", normals, t0) ** 2
    e1 = torch.einsum("pc,pvc->pv", normals, t1) ** 2
    return weighted_view_mean(torch.minimum(e0, e1), vis, weights)


class MVASMethod(TSCMethod):
    """``--method mvas``: TSC with the π/2 ambiguity, meant for ``--modality visible``.

    Reads the modality's AoLP maps like the thermal method (and honours
    ``tsc_weighting`` the same way); only the per-view residual differs.
    """

    name = "mvas"
    needs_visibility = True

    def loss(self, batch: PixelBatch, surface: Surface) -> dict[str, torch.Tensor]:
        phi = self.observed_aolp(surface)
        w = None
        if self.weights is not None:
            w = self.views.lookup(self.weights, surface.projection.flat)
        return {"tsc": ambiguous_tsc_loss(surface.normals, phi, self.views.R, surface.vis, w)}
