"""Object masks from thermal intensity: a cut between the background's and the
object's levels, then clean-up that keeps thin parts and the gaps between them.

A heated object against a room-temperature background is bright in s0. Otsu's
threshold splits the image into two classes; their medians are the background's
level ``b`` and the object's level ``o``, and a pixel is the object's where
``(s0 − b) / (o − b) > level``.

Why ``level`` is 0.3 and not Otsu's own cut (about 0.5): at a smooth object's
limb the surface is seen at grazing angles, where its emissivity falls and the
room's reflection takes its place. Averaged over the outer half-pixel, the
emissivity is 0.68, 0.53 and 0.42 of its value at normal incidence for a limb
whose radius of curvature is 10, 24 and 50 pixels (Fresnel, η = 1.5). A pixel
half covered by the object then reads 0.2–0.34 of the full contrast, so a cut at
Otsu's half-way point drops a ring of pixels whose centre ray does hit the object,
and the masks shrink. On simulated captures of 11 objects with mixed silhouette
pixels (``tpmvs simulate --subpixels 3``) the rule below disagrees with the pixels'
coverage ≥ ½ in 2.9× fewer pixels than Otsu's cut with the old opening and closing
(4.8× with one ray per pixel); the level was chosen on two other objects
(``docs/capture.md``, "Masks from the thermal image").

The clean-up no longer opens and closes the mask by default (``radius=0``):
an opening with a disk of radius r deletes every part narrower than 2r + 1
pixels (a rod, a fin, a bottle's neck seen far away), and a closing fills every
gap as narrow (between a flipper and a body). Only holes of at most ``max_hole``
pixels are filled (dead pixels), and only the ``keep`` largest connected
components are kept (a warm speck elsewhere in the room).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import ndimage

from tpmvs.errors import InputError
from tpmvs.physics._array import is_torch

DEFAULT_LEVEL = 0.3
"""Default cut between background (0) and object (1) levels; see the module's text."""


def _disk(radius: int) -> np.ndarray:
    r = np.arange(-radius, radius + 1)
    return (r[:, None] ** 2 + r[None, :] ** 2) <= radius**2


MIN_SEPARATION = 5.0
"""An object stands out when its level and the background's differ by at least this
many times the background's spread (1.4826 × its median absolute deviation). Pure
noise gives 2.3–3.0 and the simulated scenes 70–580. The object's own spread is not
used, so a gradient of 10 K along the object does not count against it. Below this
the mask is empty."""


def _levels(s0: np.ndarray, object_hotter: bool) -> tuple[float, float, float, float]:
    """Background level, object level, the background class's spread, and Otsu's
    threshold itself."""
    from skimage.filters import threshold_otsu

    if np.ptp(s0) == 0:
        raise InputError("s0", "is constant: no threshold separates object and background")
    t = float(threshold_otsu(s0))
    hi, lo = s0[s0 > t], s0[s0 <= t]
    mh, ml = float(np.median(hi)), float(np.median(lo))
    b, o, room = (ml, mh, lo) if object_hotter else (mh, ml, hi)
    return b, o, float(1.4826 * np.median(np.abs(room - b))), t


def contrast(s0: np.ndarray, object_hotter: bool = True) -> np.ndarray:
    """``(s0 − b) / (o − b)``: 0 at the background's level, 1 at the object's.

    ``b`` and ``o`` are the medians of the two classes of Otsu's threshold (for a
    colder object, ``o`` is the darker class's). Raises :class:`InputError` for a
    constant image.
    """
    b, o, _, _ = _levels(np.asarray(s0, dtype=np.float64), object_hotter)
    return (s0 - b) / (o - b)


def _fill_small_holes(m: np.ndarray, max_hole: int | None) -> np.ndarray:
    if max_hole == 0:
        return m
    filled = ndimage.binary_fill_holes(m)
    if max_hole is None:
        return filled
    holes, n = ndimage.label(filled & ~m)
    if n == 0:
        return m
    sizes = np.bincount(holes.ravel())
    small = sizes <= max_hole
    small[0] = False
    return m | small[holes]


def thermal_mask(
    s0: Any,
    object_hotter: bool = True,
    level: float | str = DEFAULT_LEVEL,
    radius: int = 0,
    keep: int = 1,
    max_hole: int | None = 2,
) -> Any:
    """Boolean object mask of a thermal intensity image.

    Args:
        s0: ``(H, W)`` intensity (radiance or counts), finite.
        object_hotter: the object is brighter than the background (default);
            ``False`` for an object colder than its surroundings.
        level: where to cut between the background's level (0) and the object's
            (1), both found by Otsu's threshold; in (0, 1). ``"otsu"`` cuts at
            Otsu's threshold itself (the behaviour before 0.3 was the default;
            it shrinks the mask at smooth limbs by about a pixel's share).
        radius: radius in pixels of a disk used for opening then closing; 0 (the
            default) skips both, which would delete parts and fill gaps narrower
            than ``2 * radius + 1`` pixels. Use 1–2 only for a speckled image.
        keep: how many of the largest connected components to keep (≥ 1).
        max_hole: fill holes of at most this many pixels (dead pixels); ``None``
            fills every hole (also a mug handle's), 0 none.

    Returns:
        ``(H, W)`` bool mask (NumPy, or a torch bool tensor on ``s0``'s device);
        empty where no object stands out of the background (the two levels differ
        by less than ``MIN_SEPARATION`` times the background's spread, as in noise).

    Raises:
        InputError: naming the argument for a non-2-D or non-finite image, a
            constant image, or a parameter out of range.
    """
    img = np.asarray(s0.detach().cpu() if is_torch(s0) else s0, dtype=np.float64)
    if img.ndim != 2:
        raise InputError("s0", f"must be a 2-D (H, W) image, got shape {img.shape}")
    if not np.all(np.isfinite(img)):
        raise InputError("s0", f"has {int((~np.isfinite(img)).sum())} non-finite pixel(s)")
    for name, v, lo in (("keep", keep, 1), ("radius", radius, 0), ("max_hole", max_hole, 0)):
        if name == "max_hole" and v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            none = " or None" if name == "max_hole" else ""
            raise InputError(name, f"must be an integer ≥ {lo}{none}, got {v!r}")
    if level != "otsu" and (
        isinstance(level, (bool, str)) or not isinstance(level, (int, float)) or not 0 < level < 1
    ):
        raise InputError("level", f"must lie in (0, 1) or be 'otsu', got {level!r}")
    b, o, spread, t = _levels(img, object_hotter)
    if abs(o - b) < MIN_SEPARATION * spread:
        m = np.zeros(img.shape, bool)  # nothing stands out of the background
        return _torch_like(m, s0)
    if level == "otsu":
        m = img > t if object_hotter else img <= t
    else:
        m = (img - b) / (o - b) > level
    if radius > 0:
        m = ndimage.binary_opening(m, _disk(radius))
        m = ndimage.binary_closing(m, _disk(radius), border_value=0)
    m = _fill_small_holes(m, max_hole)
    labels, n = ndimage.label(m)
    if n > keep:
        sizes = np.bincount(labels.ravel())[1:]
        largest = np.argsort(sizes)[::-1][:keep] + 1
        m = np.isin(labels, largest)
    return _torch_like(m, s0)


def _torch_like(m: np.ndarray, like: Any) -> Any:
    """``m`` as a torch tensor on ``like``'s device if ``like`` is one, else as is."""
    if is_torch(like):
        import torch

        return torch.as_tensor(m, device=like.device)
    return m
