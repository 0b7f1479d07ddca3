"""NeRF positional encoding ``γ(x) = [x, sin(2^k x), cos(2^k x)]_{k<L}``."""

from __future__ import annotations

import torch


def positional_encoding(x: torch.Tensor, n_freqs: int) -> torch.Tensor:
    """Encode points with ``n_freqs`` octaves (IDR/NeRF layout, input first).

    Args:
        x: ``(N, D)`` coordinates.
        n_freqs: number of frequencies ``L`` (0: identity).

    Returns:
        ``(N, D (1 + 2L))``: ``x`` then, for k = 0..L-1, ``sin(2^k x)``, ``cos(2^k x)``.
    """
    if n_freqs == 0:
        return x
    freqs = 2.0 ** torch.arange(n_freqs, device=x.device, dtype=x.dtype)
    xf = x[:, None, :] * freqs[None, :, None]  # (N, L, D)
    enc = torch.stack([torch.sin(xf), torch.cos(xf)], dim=2)  # (N, L, 2, D)
    return torch.cat([x, enc.reshape(x.shape[0], 2 * n_freqs * x.shape[1])], dim=1)


def encoded_dim(d_in: int, n_freqs: int) -> int:
    """Length of :func:`positional_encoding` output for ``d_in`` inputs."""
    return d_in * (1 + 2 * n_freqs)
