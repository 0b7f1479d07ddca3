"""Surface points differentiable in the field's parameters (IDR, Yariv et al. 2020).

For a ray ``o + t v`` whose traced hit is ``x0`` (found without gradients at the
current parameters ``θ0``), implicit differentiation of ``f(x(θ); θ) = 0`` gives

    x(θ) = x0 − v · (f(x0; θ) − f(x0; θ0)) / (∇ₓf(x0; θ0) · v),

equal to ``x0`` in value and with the exact first derivative in ``θ``.
"""

from __future__ import annotations

import torch

from tpmvs.fields.base import SDFField


def differentiable_surface_points(
    field: SDFField, x0: torch.Tensor, v: torch.Tensor, min_cos: float = 1e-3
) -> torch.Tensor:
    """Attach the parameter gradient to traced surface points.

    Args:
        field: SDF in normalised coordinates.
        x0: ``(M, 3)`` traced surface points (detached).
        v: ``(M, 3)`` unit ray directions that produced them.
        min_cos: floor of ``|∇f·v|`` against grazing rays (keeps the sign).

    Returns:
        ``(M, 3)`` points equal to ``x0`` whose gradient w.r.t. the field
        parameters follows the formula above.
    """
    with torch.enable_grad():
        x0 = x0.detach().requires_grad_(True)
        f = field.sdf(x0)
        (g0,) = torch.autograd.grad(f, x0, torch.ones_like(f), retain_graph=True)
        dot = (g0 * v).sum(-1).detach()
        sign = torch.where(dot < 0, -1.0, 1.0).to(dot)
        dot = sign * dot.abs().clamp_min(min_cos)
        x0 = x0.detach()
        return x0 - v.detach() * ((f - f.detach()) / dot)[:, None]
