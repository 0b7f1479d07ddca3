"""Linear Stokes vectors from images behind a polarizer, and AoLP/DoLP.

SPEC §1: an ideal polarizer at angle α (from +u towards +v) passes
``I(α) = ½ (s0 + s1 cos 2α + s2 sin 2α)``. A real polarizer with extinction
ratio ``r = T_max/T_min`` passes ``½ (s0 + d (s1 cos 2α + s2 sin 2α))`` with
diattenuation ``d = (r − 1)/(r + 1)`` (its total transmission is folded into
the radiometric calibration). Stokes are channels-last ``(..., 3)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from tpmvs.errors import InputError
from tpmvs.physics._array import is_torch

_QUAD = (0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4)


def _angles(angles_rad: Any) -> np.ndarray:
    a = np.asarray(
        angles_rad.detach().cpu() if is_torch(angles_rad) else angles_rad, dtype=np.float64
    ).reshape(-1)
    if not np.all(np.isfinite(a)):
        raise InputError("angles_rad", "has non-finite angles")
    return a


def _diattenuation(extinction_ratio: float | None) -> float:
    if extinction_ratio is None:
        return 1.0
    if not (math.isfinite(extinction_ratio) and extinction_ratio > 1):
        raise InputError("extinction_ratio", f"must be T_max/T_min > 1, got {extinction_ratio}")
    return (extinction_ratio - 1.0) / (extinction_ratio + 1.0)


def distinct_angles_mod_pi(angles_rad: Any, tol: float = 1e-4) -> int:
    """How many of the polarizer angles differ modulo π (tolerance ``tol`` rad)."""
    a = np.sort(_angles(angles_rad) % math.pi)
    if a.size == 0:
        return 0
    gaps = np.diff(np.concatenate([a, [a[0] + math.pi]]))
    return max(1, int((gaps > tol).sum()))


def polarizer_matrix(angles_rad: Any, extinction_ratio: float | None = None) -> np.ndarray:
    """``(A, 3)`` matrix M with ``I = M s``: rows ``½ (1, d cos 2α, d sin 2α)``."""
    a, d = _angles(angles_rad), _diattenuation(extinction_ratio)
    return 0.5 * np.stack([np.ones_like(a), d * np.cos(2 * a), d * np.sin(2 * a)], axis=-1)


def _quad_order(a: np.ndarray) -> list[int] | None:
    """Indices of 0/45/90/135° in ``a`` (mod π) if ``a`` is exactly that set."""
    if a.size != 4:
        return None
    m = a % math.pi
    order = []
    for q in _QUAD:
        hit = np.flatnonzero(np.abs((m - q + math.pi / 2) % math.pi - math.pi / 2) < 1e-9)
        if hit.size != 1:
            return None
        order.append(int(hit[0]))
    return order


def _as_float(images: Any, name: str) -> Any:
    if is_torch(images):
        import torch

        x = images if images.is_floating_point() else images.to(torch.get_default_dtype())
        bad = ~torch.isfinite(x)
    else:
        x = np.asarray(images)
        x = x if np.issubdtype(x.dtype, np.floating) else x.astype(np.float64)
        bad = ~np.isfinite(x)
    if bool(bad.any()):
        raise InputError(name, f"has {int(bad.sum())} non-finite pixel value(s)")
    return x


def stokes_from_polarizer_images(
    images: Any, angles_rad: Sequence[float] | Any, extinction_ratio: float | None = None
) -> Any:
    """Linear Stokes vectors from ``A ≥ 3`` images at polarizer angles.

    Least squares ``s = M⁺ I`` for any angles with at least 3 distinct values
    mod π (exact on noiseless images); the closed form of SPEC §1
    (``s0 = ½ΣI``, ``s1 = I0 − I90``, ``s2 = I45 − I135``) for 0/45/90/135°.

    Args:
        images: ``(..., A)`` intensities, channels-last (NumPy or torch).
        angles_rad: ``(A,)`` polarizer angles in radians (from +u towards +v).
        extinction_ratio: polarizer ``T_max/T_min`` (> 1); ``None`` = ideal.

    Returns:
        ``(..., 3)`` Stokes ``(s0, s1, s2)``, same kind (and device) as ``images``.
    """
    x = _as_float(images, "images")
    a = _angles(angles_rad)
    if x.ndim == 0 or x.shape[-1] != a.size:
        raise InputError(
            "images", f"last axis must hold one image per angle ({a.size}), got {tuple(x.shape)}"
        )
    if distinct_angles_mod_pi(a) < 3:
        raise InputError("angles_rad", "need at least 3 distinct angles mod π for (s0, s1, s2)")
    d = _diattenuation(extinction_ratio)
    order = _quad_order(a)
    if order is not None:
        i0, i45, i90, i135 = (x[..., k] for k in order)
        parts = [0.5 * (i0 + i45 + i90 + i135), (i0 - i90) / d, (i45 - i135) / d]
        if is_torch(x):
            import torch

            return torch.stack(parts, dim=-1)
        return np.stack(parts, axis=-1)
    pinv = np.linalg.pinv(polarizer_matrix(a, extinction_ratio))  # (3, A)
    if is_torch(x):
        import torch

        return x @ torch.as_tensor(pinv.T, dtype=x.dtype, device=x.device)
    return x @ pinv.T


def polarizer_images_from_stokes(
    stokes: Any, angles_rad: Sequence[float] | Any, extinction_ratio: float | None = None
) -> Any:
    """Images behind a polarizer at each angle: ``I(α) = ½ (s0 + d(s1 cos2α + s2 sin2α))``.

    Args:
        stokes: ``(..., 3)`` (or ``(..., 4)``; s3 is ignored) Stokes vectors.
        angles_rad: ``(A,)`` polarizer angles in radians.
        extinction_ratio: polarizer ``T_max/T_min`` (> 1); ``None`` = ideal.

    Returns:
        ``(..., A)`` intensities, same kind as ``stokes``.
    """
    s = _as_float(stokes, "stokes")
    if s.ndim == 0 or s.shape[-1] not in (3, 4):
        raise InputError("stokes", f"last axis must be 3 or 4 components, got {tuple(s.shape)}")
    M = polarizer_matrix(angles_rad, extinction_ratio)  # (A, 3)
    if is_torch(s):
        import torch

        return s[..., :3] @ torch.as_tensor(M.T, dtype=s.dtype, device=s.device)
    return s[..., :3] @ M.T


def _check_stokes(stokes: Any) -> None:
    if stokes.ndim == 0 or stokes.shape[-1] < 3:
        raise InputError("stokes", f"last axis must hold (s0, s1, s2), got {tuple(stokes.shape)}")


def aolp(stokes: Any) -> Any:
    """Angle of linear polarization ``½ atan2(s2, s1) mod π``, radians in [0, π).

    Args:
        stokes: ``(..., 3)`` Stokes vectors (NumPy or torch).

    Returns:
        ``(...)`` AoLP, measured from +u towards +v (SPEC §1).
    """
    _check_stokes(stokes)
    if is_torch(stokes):
        import torch

        a = torch.remainder(0.5 * torch.atan2(stokes[..., 2], stokes[..., 1]), math.pi)
        return torch.where(a >= math.pi, a - math.pi, a)
    s = np.asarray(stokes, dtype=np.float64)
    a = (0.5 * np.arctan2(s[..., 2], s[..., 1])) % math.pi
    return np.where(a >= math.pi, a - math.pi, a)


def dolp(stokes: Any) -> Any:
    """Degree of linear polarization ``√(s1² + s2²)/s0`` (0 where ``s0 ≤ 0``).

    Differentiable for torch input (gradient 0, not NaN, where s1 = s2 = 0).

    Args:
        stokes: ``(..., 3)`` Stokes vectors.

    Returns:
        ``(...)`` DoLP (≥ 0; may exceed 1 in noisy data).
    """
    _check_stokes(stokes)
    if is_torch(stokes):
        import torch

        s0, p2 = stokes[..., 0], stokes[..., 1] ** 2 + stokes[..., 2] ** 2
        ok = (s0 > 0) & (p2 > 0)
        num = torch.sqrt(torch.where(ok, p2, torch.ones_like(p2)))
        return torch.where(ok, num / torch.where(ok, s0, torch.ones_like(s0)), torch.zeros_like(s0))
    s = np.asarray(stokes, dtype=np.float64)
    s0 = s[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.hypot(s[..., 1], s[..., 2]) / s0
    return np.where(s0 > 0, out, 0.0)
