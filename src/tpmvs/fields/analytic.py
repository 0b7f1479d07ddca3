"""Closed-form SDF fields: a sphere and an axis-aligned ellipsoid.

Oracles for tests and sanity checks of the tracer and the losses; they have no
trainable parameters except an optional learnable radius of the sphere.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from tpmvs.fields.base import SDFField


class AnalyticSphere(SDFField):
    """Exact SDF ``‖x − c‖ − r`` of a sphere in normalised coordinates.

    Args:
        radius: sphere radius ``r``.
        center: ``(3,)`` centre ``c``.
        learnable: make ``radius`` an ``nn.Parameter`` (for gradient tests).
    """

    def __init__(
        self, radius: float = 0.5, center: Sequence[float] = (0, 0, 0), learnable: bool = False
    ) -> None:
        super().__init__()
        r = torch.tensor(float(radius), dtype=torch.float64)
        if learnable:
            self.radius = nn.Parameter(r)
        else:
            self.register_buffer("radius", r)
        self.register_buffer("center", torch.tensor(center, dtype=torch.float64))

    def sdf_and_feature(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        c = self.center.to(x)
        f = torch.linalg.norm(x - c, dim=-1) - self.radius.to(x)
        return f, x.new_zeros((x.shape[0], 0))


class AnalyticEllipsoid(SDFField):
    """Approximate SDF of an axis-aligned ellipsoid with semi-axes ``axes``.

    Uses ``k0 (k0 − 1) / k1`` with ``k0 = ‖x/a‖``, ``k1 = ‖x/a²‖`` (Quilez): exact
    on the surface and with the right sign everywhere, which is all the tests need.
    """

    def __init__(self, axes: Sequence[float] = (0.6, 0.45, 0.35)) -> None:
        super().__init__()
        self.register_buffer("axes", torch.tensor(axes, dtype=torch.float64))

    def sdf_and_feature(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        a = self.axes.to(x)
        k0 = torch.linalg.norm(x / a, dim=-1)
        k1 = torch.linalg.norm(x / (a * a), dim=-1).clamp_min(1e-12)
        return k0 * (k0 - 1.0) / k1, x.new_zeros((x.shape[0], 0))
