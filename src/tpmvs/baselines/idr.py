"""Thermal IDR (Yariv et al., NeurIPS 2020) on the thermal intensity s0.

IDR's rendering network maps a surface point, its SDF gradient, the viewing
direction (positional encoding, 4 frequencies) and the SDF network's feature
vector (256 values) to a colour; here one channel, the normalised s0. The data
term is IDR's L1 photometric loss over the pixels whose ray hits inside the
mask, summed and divided by the batch size. Silhouette, Eikonal, field and
tracer are the shared trainer's; the network sizes are IDR's own.
"""

from __future__ import annotations

import itertools

import numpy as np
import torch
from torch import nn

from tpmvs.errors import InputError
from tpmvs.fields.encoding import encoded_dim, positional_encoding
from tpmvs.recon.methods import Method, PixelBatch, Surface

IDR_FEATURE_DIM = 256
"""Length of the SDF feature vector IDR feeds to its rendering network."""


class RenderingNetwork(nn.Module):
    """IDR's rendering MLP ``(x, ∇f, v, z) -> c ∈ [-1, 1]^d_out``.

    Args:
        feature_dim: length of the SDF feature vector ``z``.
        width: hidden width (IDR: 512).
        depth: hidden layers (IDR: 4).
        n_view_freqs: positional-encoding frequencies of ``v`` (IDR: 4).
        d_out: output channels (1: s0).
        weight_norm: weight-normalise the linear layers (IDR does).
    """

    def __init__(
        self,
        feature_dim: int = IDR_FEATURE_DIM,
        width: int = 512,
        depth: int = 4,
        n_view_freqs: int = 4,
        d_out: int = 1,
        weight_norm: bool = True,
    ) -> None:
        super().__init__()
        self.n_view_freqs = n_view_freqs
        dims = [3 + encoded_dim(3, n_view_freqs) + 3 + feature_dim] + [width] * depth + [d_out]
        layers = []
        for a, b in itertools.pairwise(dims):
            lin = nn.Linear(a, b)
            layers.append(nn.utils.parametrizations.weight_norm(lin) if weight_norm else lin)
        self.layers = nn.ModuleList(layers)

    def forward(
        self, points: torch.Tensor, gradients: torch.Tensor, dirs: torch.Tensor, feat: torch.Tensor
    ) -> torch.Tensor:
        """``(N, 3)`` points, ``(N, 3)`` SDF gradients, ``(N, 3)`` unit ray
        directions, ``(N, F)`` features -> ``(N, d_out)`` in [-1, 1]."""
        h = torch.cat([points, positional_encoding(dirs, self.n_view_freqs), gradients, feat], 1)
        for i, lin in enumerate(self.layers):
            h = lin(h)
            if i < len(self.layers) - 1:
                h = torch.relu(h)
        return torch.tanh(h)


def normalise_intensity(
    s0: np.ndarray, masks: np.ndarray, lo_pct: float = 1.0, hi_pct: float = 99.0
) -> np.ndarray:
    """Map ``(V, H, W)`` intensities to [-1, 1] (IDR's image range): the in-mask
    ``lo_pct``/``hi_pct`` percentiles go to -1/1, values beyond are clipped.

    Raises:
        InputError: if the in-mask intensities are constant or not finite.
    """
    vals = np.asarray(s0, np.float64)[np.asarray(masks, bool)]
    if vals.size == 0 or not np.all(np.isfinite(vals)):
        raise InputError("s0", "needs finite intensities inside the masks")
    lo, hi = np.percentile(vals, [lo_pct, hi_pct])
    if not hi > lo:
        raise InputError("s0", f"is constant inside the masks ({lo:.4g}): nothing to fit")
    return np.clip(2.0 * (np.asarray(s0, np.float64) - lo) / (hi - lo) - 1.0, -1.0, 1.0)


def photometric_l1(pred: torch.Tensor, target: torch.Tensor, n_pixels: int) -> torch.Tensor:
    """IDR's ``Σ |pred − target| / n_pixels`` over the pixels that hit in the mask."""
    if pred.numel() == 0:
        return pred.sum() * 0.0
    return (pred - target).abs().sum() / max(int(n_pixels), 1)


class IDRMethod(Method):
    """``--method idr``: photometric L1 on normalised s0, meant for ``--modality thermal``."""

    name = "idr"
    needs_visibility = False
    feature_dim = IDR_FEATURE_DIM

    def prepare(self, modality, views, config) -> None:
        super().prepare(modality, views, config)
        if modality.stokes is None:
            raise InputError(
                "modality", f"{modality.name!r} has no intensity (Stokes s0) for IDR's loss"
            )
        s0 = normalise_intensity(modality.stokes[..., 0], modality.masks)
        self.target = torch.as_tensor(s0, device=views.K.device, dtype=views.K.dtype)
        # built here, after the trainer seeded torch, so that runs are reproducible
        self.render = RenderingNetwork(self.feature_dim).to(views.K.device)

    def extra_modules(self) -> dict[str, nn.Module]:
        return {"rendering": self.render}

    def loss(self, batch: PixelBatch, surface: Surface) -> dict[str, torch.Tensor]:
        sel = surface.sel
        pred = self.render(surface.points, surface.gradients, batch.dirs[sel], surface.features)
        flat = self.target.reshape(self.views.n_views, -1)
        target = flat[batch.view_ids[sel], batch.flat[sel]]
        return {"photometric": photometric_l1(pred[:, 0], target, batch.mask.numel())}
