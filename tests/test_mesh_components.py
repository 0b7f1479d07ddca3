"""Mesh extraction keeps the parts that are cut off from the body (component_share)."""

from __future__ import annotations

import numpy as np
import torch

from tpmvs.fields.analytic import AnalyticSphere
from tpmvs.recon.config import preset
from tpmvs.recon.mesh import extract_mesh


class TwoSpheres(torch.nn.Module):
    """A body (r = 0.5) and a detached small part (r = 0.1): the union's exact SDF."""

    def __init__(self) -> None:
        super().__init__()
        self.a = AnalyticSphere(0.5, (-0.3, 0.0, 0.0))
        self.b = AnalyticSphere(0.1, (0.6, 0.0, 0.0))

    def sdf_and_feature(self, x):
        fa, feat = self.a.sdf_and_feature(x)
        return torch.minimum(fa, self.b.sdf_and_feature(x)[0]), feat

    def sdf(self, x):
        return self.sdf_and_feature(x)[0]


def test_component_share_keeps_the_small_part_and_one_keeps_only_the_body():
    field, scale = TwoSpheres(), np.eye(4)
    only = extract_mesh(field, scale, 64)
    both = extract_mesh(field, scale, 64, component_share=0.01)
    assert len(only.split(only_watertight=False)) == 1
    assert only.bounds[1, 0] < 0.25  # the body alone
    parts = both.split(only_watertight=False)
    assert len(parts) == 2
    # the areas match the two spheres' (4 pi r^2) to the resolution of the grid
    areas = sorted(p.area for p in parts)
    np.testing.assert_allclose(areas, [4 * np.pi * 0.1**2, 4 * np.pi * 0.5**2], rtol=0.05)
    ratio = len(parts[1].faces) / len(parts[0].faces)
    small_share = min(ratio, 1 / ratio)
    kept = extract_mesh(field, scale, 64, component_share=1.5 * small_share)
    assert len(kept.split(only_watertight=False)) == 1  # below the share: dropped
    assert preset("fast").component_share <= 1.0
