"""Object masks from thermal intensity: Otsu threshold + morphological clean-up.

A heated object against a room-temperature background is bright in s0; a
global Otsu threshold separates the two, and opening/closing, hole filling and
keeping the largest connected components remove noise and speckle.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import ndimage

from tpmvs.errors import InputError
from tpmvs.physics._array import is_torch


def _disk(radius: int) -> np.ndarray:
    r = np.arange(-radius, radius + 1)
    return (r[:, None] ** 2 + r[None, :] ** 2) <= radius**2


def thermal_mask(
    s0: Any,
    object_hotter: bool = True,
    radius: int = 2,
    keep: int = 1,
    fill_holes: bool = True,
) -> Any:
    """Boolean object mask of a thermal intensity image.

    Args:
        s0: ``(H, W)`` intensity (radiance or counts), finite.
        object_hotter: the object is brighter than the background (default);
            ``False`` for an object colder than its surroundings.
        radius: radius in pixels of the disk used for opening then closing
            (0 disables the morphology).
        keep: how many of the largest connected components to keep (≥ 1).
        fill_holes: fill holes enclosed by the object.

    Returns:
        ``(H, W)`` bool mask (NumPy, or a torch bool tensor on ``s0``'s device).
    """
    from skimage.filters import threshold_otsu

    img = np.asarray(s0.detach().cpu() if is_torch(s0) else s0, dtype=np.float64)
    if img.ndim != 2:
        raise InputError("s0", f"must be a 2-D (H, W) image, got shape {img.shape}")
    if not np.all(np.isfinite(img)):
        raise InputError("s0", f"has {int((~np.isfinite(img)).sum())} non-finite pixel(s)")
    if keep < 1 or radius < 0:
        raise InputError("keep" if keep < 1 else "radius", "must be ≥ 1 (keep) / ≥ 0 (radius)")
    if np.ptp(img) == 0:
        raise InputError("s0", "is constant: no threshold separates object and background")
    t = threshold_otsu(img)
    m = img > t if object_hotter else img <= t
    if radius > 0:
        m = ndimage.binary_opening(m, _disk(radius))
        m = ndimage.binary_closing(m, _disk(radius), border_value=0)
    if fill_holes:
        m = ndimage.binary_fill_holes(m)
    labels, n = ndimage.label(m)
    if n > keep:
        sizes = np.bincount(labels.ravel())[1:]
        largest = np.argsort(sizes)[::-1][:keep] + 1
        m = np.isin(labels, largest)
    if is_torch(s0):
        import torch

        return torch.as_tensor(m, device=s0.device)
    return m
