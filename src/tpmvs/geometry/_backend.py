"""Tiny NumPy/torch dispatch so geometry works on either kind of array."""

from __future__ import annotations

from typing import Any

import numpy as np


def is_torch(x: Any) -> bool:
    return type(x).__module__.startswith("torch")


def like(value: Any, ref: Any) -> Any:
    """``value`` as an array of the same kind, dtype and device as ``ref``."""
    if is_torch(ref):
        import torch

        return torch.as_tensor(value, dtype=ref.dtype, device=ref.device)
    return np.asarray(value, dtype=np.result_type(ref, np.float64))


def stack(xs: list[Any], axis: int = -1) -> Any:
    if is_torch(xs[0]):
        import torch

        return torch.stack(xs, dim=axis)
    return np.stack(xs, axis=axis)


def norm(x: Any, axis: int = -1, keepdims: bool = True) -> Any:
    if is_torch(x):
        return x.norm(dim=axis, keepdim=keepdims)
    return np.linalg.norm(x, axis=axis, keepdims=keepdims)


def inv(x: Any) -> Any:
    if is_torch(x):
        import torch

        return torch.linalg.inv(x)
    return np.linalg.inv(x)


def atan2(y: Any, x: Any) -> Any:
    if is_torch(y):
        import torch

        return torch.atan2(y, x)
    return np.arctan2(y, x)


def arccos(x: Any) -> Any:
    if is_torch(x):
        return x.clamp(-1.0, 1.0).acos()
    return np.arccos(np.clip(x, -1.0, 1.0))


def mT(x: Any) -> Any:
    """Transpose of the last two axes."""
    return x.swapaxes(-1, -2)


def cat(xs: list[Any], axis: int = -1) -> Any:
    if is_torch(xs[0]):
        import torch

        return torch.cat(xs, dim=axis)
    return np.concatenate(xs, axis=axis)


def ones_like(x: Any) -> Any:
    if is_torch(x):
        import torch

        return torch.ones_like(x)
    return np.ones_like(x)
