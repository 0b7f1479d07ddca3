"""The interface every SDF field implements, and the config that builds one.

A field maps **normalised** coordinates (the object lies inside the unit sphere;
``x_world = scale_mat @ x``) to a signed distance, negative inside the object.
Fields may also emit a feature vector per point (for IDR's rendering network).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import torch
from torch import nn


@dataclass
class FieldConfig:
    """Which SDF field to build and its size."""

    kind: str = "mlp"
    """``"mlp"`` (SPEC §4 network) or ``"grid"`` (``tpmvs.fields.grid``)."""
    width: int = 512
    """Hidden width of the MLP."""
    depth: int = 8
    """Number of hidden layers of the MLP."""
    skip_in: tuple[int, ...] = (4,)
    """Layers whose input is concatenated with the encoded input (IDR skip)."""
    n_freqs: int = 10
    """Positional-encoding frequencies (0 disables the encoding)."""
    softplus_beta: float = 100.0
    """β of the Softplus activations."""
    init_radius: float = 0.6
    """Radius of the sphere the geometric initialisation starts from."""
    weight_norm: bool = True
    """Weight-normalise the linear layers."""
    feature_dim: int = 0
    """Length of the feature vector emitted beside the SDF (0: none)."""
    grid_options: dict | None = None
    """Free-form options passed to ``tpmvs.fields.grid`` for ``kind="grid"``."""


class SDFField(nn.Module, ABC):
    """Abstract signed distance field in normalised coordinates.

    Subclasses implement :meth:`sdf_and_feature`; they may override
    :meth:`sdf_and_gradient` with an analytic or finite-difference gradient.

    Attributes:
        feature_dim: length ``F`` of the feature vector (0 allowed).
    """

    feature_dim: int = 0

    @abstractmethod
    def sdf_and_feature(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """SDF and features.

        Args:
            x: ``(N, 3)`` normalised points.

        Returns:
            ``sdf`` ``(N,)`` and ``feature`` ``(N, F)`` (``F = feature_dim``).
        """

    def sdf(self, x: torch.Tensor) -> torch.Tensor:
        """``(N, 3)`` normalised points -> ``(N,)`` signed distance (negative inside)."""
        return self.sdf_and_feature(x)[0]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.sdf(x)

    def sdf_and_gradient(
        self, x: torch.Tensor, create_graph: bool = True
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """SDF and its spatial gradient ``∇ₓf``.

        Args:
            x: ``(N, 3)`` normalised points (need not require grad).
            create_graph: keep the graph so that losses on the gradient (Eikonal,
                TSC normals) backpropagate into the parameters.

        Returns:
            ``sdf`` ``(N,)`` and ``gradient`` ``(N, 3)``.
        """
        with torch.enable_grad():
            xg = x if x.requires_grad else x.detach().requires_grad_(True)
            f = self.sdf(xg)
            (g,) = torch.autograd.grad(
                f, xg, torch.ones_like(f), create_graph=create_graph, retain_graph=create_graph
            )
        if not create_graph:
            f = f.detach()
        return f, g
