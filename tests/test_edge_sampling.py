"""Boundary-band pixel sampling (TrainConfig.edge_fraction, recon.sampling.mask_edges)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import ndimage

from tpmvs.errors import InputError
from tpmvs.recon.sampling import PixelSampler, mask_edges


def _masks() -> torch.Tensor:
    m = torch.zeros(2, 40, 50, dtype=torch.bool)
    m[0, 10:30, 10:30] = True
    m[1, 5:35, 24:25] = True  # a rod one pixel wide
    return m


def test_mask_edges_is_the_band_of_city_block_distance_px_around_the_boundary():
    m = _masks()
    for px in (1, 3):
        got = mask_edges(m, px).numpy()
        for v in range(2):
            mv = m[v].numpy()
            # SciPy's exact city-block distance transforms, from each side of the boundary
            d_out = ndimage.distance_transform_cdt(~mv, metric="taxicab")
            d_in = ndimage.distance_transform_cdt(mv, metric="taxicab")
            want = np.where(mv, d_in <= px, d_out <= px)
            assert np.array_equal(got[v], want)
    assert mask_edges(m, 1)[1, 5:35, 24].all()  # the whole thin rod is edge
    with pytest.raises(InputError, match="edge_px"):
        mask_edges(m, 0)


def test_edge_share_comes_from_the_band_and_zero_changes_nothing():
    m = _masks()
    a = PixelSampler(m, "mask", 0.5, seed=3)
    b = PixelSampler(m, "mask", 0.5, seed=3)
    b.set_edges(mask_edges(m, 2), 0.0)
    for _ in range(3):
        assert all(torch.equal(x, y) for x, y in zip(a.sample(64), b.sample(64), strict=True))
    c = PixelSampler(m, "mask", 0.5, seed=3)
    edges = mask_edges(m, 2)
    c.set_edges(edges, 0.25)
    v, f = c.sample(4000)
    flat = edges.reshape(2, -1)
    in_edge = flat[v, f]
    # 1000 drawn from the band, plus the in-mask and uniform draws that fall there
    assert in_edge[-1000:].all()
    share_rest = in_edge[:-1000].float().mean().item()
    assert in_edge.float().mean().item() == pytest.approx(0.25 + 0.75 * share_rest, abs=1e-6)
    with pytest.raises(InputError, match="edge_fraction"):
        c.set_edges(edges, 0.6)
