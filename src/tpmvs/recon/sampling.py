"""Deterministic pixel sampling over all views (seeded, checkpointable)."""

from __future__ import annotations

import torch

from tpmvs.errors import InputError


class PixelSampler:
    """Draws ``(view, flat pixel)`` pairs from ``(V, H, W)`` masks.

    Args:
        masks: ``(V, H, W)`` bool (any device; sampling runs on the CPU).
        mode: ``"uniform"`` over all pixels, or ``"mask"``: ``mask_fraction`` of
            each batch from inside the masks, the rest uniform.
        mask_fraction: see ``mode``.
        seed: seed of the private generator (its state is checkpointed).
        domain: ``(V, H, W)`` bool pixels the uniform share is drawn from
            (default: all); e.g. the pixels whose rays meet the unit sphere.
    """

    def __init__(
        self,
        masks: torch.Tensor,
        mode: str,
        mask_fraction: float,
        seed: int,
        domain: torch.Tensor | None = None,
    ) -> None:
        if mode not in ("uniform", "mask"):
            raise InputError("pixel_sampling", f"use 'uniform' or 'mask', got {mode!r}")
        if not 0 <= mask_fraction <= 1:
            raise InputError("mask_fraction", f"must lie in [0, 1], got {mask_fraction}")
        m = masks.detach().cpu().reshape(masks.shape[0], -1)
        self.n_views, self.n_pix = m.shape
        self.mode, self.fraction = mode, mask_fraction
        self.inside = m.reshape(-1).nonzero().squeeze(1)
        self.domain = None
        if domain is not None:
            self.domain = (domain.detach().cpu().reshape(-1) | m.reshape(-1)).nonzero().squeeze(1)
        self.gen = torch.Generator().manual_seed(int(seed))
        self.edges, self.edge_fraction = None, 0.0
        self.focus, self.focus_cdf, self.focus_fraction = None, None, 0.0

    def set_edges(self, edges: torch.Tensor, fraction: float) -> None:
        """Draw ``fraction`` of each batch from the ``(V, H, W)`` bool pixels ``edges``
        (e.g. :func:`mask_edges`), out of the uniform share."""
        share = self.fraction if self.mode == "mask" else 0.0
        if not 0 <= fraction <= 1 - share:
            raise InputError("edge_fraction", f"must lie in [0, {1 - share:g}], got {fraction}")
        flat = edges.detach().cpu().reshape(-1).nonzero().squeeze(1)
        self.edges, self.edge_fraction = (flat, float(fraction)) if flat.numel() else (None, 0.0)

    def set_focus(self, weights: torch.Tensor, fraction: float) -> None:
        """Draw ``fraction`` of each batch with probability proportional to the ``(V, H, W)``
        non-negative ``weights`` (e.g. :func:`tpmvs.recon.focus.residual_map`, in-mask),
        out of the in-mask share in mode ``mask`` (the background keeps its share), out
        of the uniform share otherwise; all-zero weights give those pixels back."""
        room = self.fraction if self.mode == "mask" else 1 - self.edge_fraction
        if not 0 <= fraction <= room:
            where = "in-mask" if self.mode == "mask" else "uniform"
            raise InputError(
                "residual_fraction",
                f"must lie in [0, {room:g}] (the {where} share it comes out of), got {fraction}",
            )
        w = weights.detach().cpu().to(torch.float64).reshape(-1)
        if w.numel() != self.n_views * self.n_pix or not bool(torch.isfinite(w).all()):
            raise InputError("residual_fraction", "the weights must be finite, one per pixel")
        flat = (w > 0).nonzero().squeeze(1)
        self.focus_fraction = float(fraction)
        if not flat.numel():
            self.focus, self.focus_cdf = None, None
            return
        self.focus, self.focus_cdf = flat, torch.cumsum(w[flat], 0)

    def sample(self, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        """``n`` samples: ``(view_ids (n,), flat (n,))`` long CPU tensors."""
        n_in = round(n * self.fraction) if self.mode == "mask" else 0
        n_edge = round(n * self.edge_fraction) if self.edges is not None else 0
        n_focus = round(n * self.focus_fraction) if self.focus is not None else 0
        if self.mode == "mask":
            n_in -= n_focus
        n_uni = n - n_in - n_edge - n_focus
        if self.domain is None:
            g = torch.randint(0, self.n_views * self.n_pix, (n_uni,), generator=self.gen)
        else:
            g = self.domain[torch.randint(0, self.domain.numel(), (n_uni,), generator=self.gen)]
        if n_in:
            pick = torch.randint(0, self.inside.numel(), (n_in,), generator=self.gen)
            g = torch.cat([self.inside[pick], g])
        if n_edge:
            pick = torch.randint(0, self.edges.numel(), (n_edge,), generator=self.gen)
            g = torch.cat([g, self.edges[pick]])
        if n_focus:
            u = torch.rand(n_focus, generator=self.gen, dtype=torch.float64) * self.focus_cdf[-1]
            pick = torch.searchsorted(self.focus_cdf, u, right=True)
            pick = pick.clamp_max(self.focus.numel() - 1)
            g = torch.cat([g, self.focus[pick]])
        return g // self.n_pix, g % self.n_pix

    def steps_per_pass(self, batch: int) -> int:
        """Batches of ``batch`` pixels in one pass over the domain (an MVAS epoch)."""
        size = self.n_views * self.n_pix if self.domain is None else self.domain.numel()
        return max(1, -(-size // max(int(batch), 1)))

    def uniform_points(self, n: int) -> torch.Tensor:
        """``(n, 3)`` float32 points uniform in ``[-1, 1]³`` (Eikonal samples)."""
        return torch.rand((n, 3), generator=self.gen) * 2 - 1

    def state(self) -> torch.Tensor:
        return self.gen.get_state()

    def set_state(self, state: torch.Tensor) -> None:
        self.gen.set_state(state)


def mask_edges(masks: torch.Tensor, px: int) -> torch.Tensor:
    """``(V, H, W)`` bool: pixels within ``px`` (city-block) of a mask's boundary, inside
    or outside: the mask grown by ``px`` minus the mask shrunk by ``px``. A part of the
    object thinner than ``2 px`` lies wholly in it."""
    if px < 1:
        raise InputError("edge_px", f"must be >= 1, got {px}")
    kernel = torch.tensor([[0.0, 1.0, 0.0], [1.0, 1.0, 1.0], [0.0, 1.0, 0.0]])[None, None]

    def grow(m: torch.Tensor) -> torch.Tensor:
        x = m.detach().cpu().to(torch.float32)[:, None]
        for _ in range(int(px)):
            x = (torch.nn.functional.conv2d(x, kernel, padding=1) > 0).to(x.dtype)
        return x[:, 0].bool()

    m = masks.detach().cpu().bool()
    return grow(m) & grow(~m)
