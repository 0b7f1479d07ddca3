"""Colour maps of AoLP and DoLP, and an atomic PNG writer.

AoLP is cyclic with period π, so it is shown as hue (0 and π both red); DoLP is
shown as brightness (value), alone or on top of the AoLP hue.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from tpmvs._atomic import atomic_write_bytes
from tpmvs.errors import InputError
from tpmvs.physics._array import is_torch


def _np(x: Any, name: str) -> np.ndarray:
    a = np.asarray(x.detach().cpu() if is_torch(x) else x, dtype=np.float64)
    if a.ndim == 0:
        raise InputError(name, "must be an image, got a scalar")
    return a


def dolp_scale(dolp: Any, vmax: float | None = None) -> float:
    """The DoLP drawn at full brightness by the colour maps.

    Args:
        dolp: DoLP values ``(...)`` (NaN ignored), e.g. those inside the object mask.
        vmax: a fixed scale; None: the 99th percentile of the finite values.

    Returns:
        ``vmax``, or the percentile; 1.0 where that is not > 0 (no finite values).
    """
    if vmax is None:
        d = _np(np.atleast_1d(dolp), "dolp")
        finite = d[np.isfinite(d)]
        vmax = float(np.percentile(finite, 99)) if finite.size else 1.0
    return float(vmax) if vmax > 0 else 1.0


def _value(dolp: np.ndarray, vmax: float | None) -> np.ndarray:
    vmax = dolp_scale(dolp, vmax)
    return np.clip(np.nan_to_num(dolp / vmax, nan=0.0), 0.0, 1.0)


def _hsv(h: np.ndarray, s: np.ndarray, v: np.ndarray, mask: Any) -> np.ndarray:
    from matplotlib.colors import hsv_to_rgb

    rgb = hsv_to_rgb(np.stack(np.broadcast_arrays(h, s, v), axis=-1))
    if mask is not None:
        rgb = rgb * np.asarray(mask, dtype=bool)[..., None]
    return rgb


def aolp_to_rgb(aolp: Any, mask: Any = None) -> np.ndarray:
    """AoLP ``(...)`` in radians → ``(..., 3)`` RGB in [0, 1], hue = AoLP/π.

    0 (along +u) is red, π/4 yellow-green, π/2 (along +v) cyan, 3π/4 blue-violet.
    NaN and pixels outside ``mask`` are black.
    """
    a = _np(aolp, "aolp")
    h = np.nan_to_num(np.mod(a, math.pi) / math.pi, nan=0.0)
    v = np.where(np.isfinite(a), 1.0, 0.0)
    return _hsv(h, np.ones_like(h), v, mask)


def dolp_to_rgb(dolp: Any, vmax: float | None = None, mask: Any = None) -> np.ndarray:
    """DoLP ``(...)`` → ``(..., 3)`` grey RGB, value = DoLP/vmax clipped to [0, 1].

    ``vmax=None`` uses the 99th percentile of the finite DoLP values.
    """
    v = _value(_np(dolp, "dolp"), vmax)
    return _hsv(np.zeros_like(v), np.zeros_like(v), v, mask)


def aolp_dolp_to_rgb(
    aolp: Any, dolp: Any, vmax: float | None = None, mask: Any = None
) -> np.ndarray:
    """Both at once: hue = AoLP/π, value = DoLP/vmax (``(..., 3)`` in [0, 1])."""
    a, d = _np(aolp, "aolp"), _np(dolp, "dolp")
    if a.shape != d.shape:
        raise InputError("dolp", f"shape {d.shape} differs from aolp's {a.shape}")
    h = np.nan_to_num(np.mod(a, math.pi) / math.pi, nan=0.0)
    return _hsv(h, np.ones_like(h), _value(d, vmax), mask)


def aolp_dolp_key(size: int = 129) -> np.ndarray:
    """The colour key of :func:`aolp_dolp_to_rgb`: a disc drawn in image axes.

    The pixel at offset ``(du, dv)`` from the centre (u right, v down, as in the
    image) has the colour of AoLP = ``atan2(dv, du) mod π`` (so a polarization
    direction drawn through the centre meets its own colour at the rim) and
    DoLP/vmax = distance / radius; outside the disc is black.

    Args:
        size: side in pixels (odd sizes have a centre pixel).

    Returns:
        ``(size, size, 3)`` RGB in [0, 1].
    """
    if not size >= 3:
        raise InputError("size", f"must be >= 3 pixels, got {size}")
    c = (size - 1) / 2
    v, u = np.mgrid[0:size, 0:size] - c
    r = np.hypot(u, v) / c
    rgb = aolp_dolp_to_rgb(np.arctan2(v, u), np.minimum(r, 1.0), vmax=1.0)
    return rgb * (r <= 1.0)[..., None]


def to_uint(image: Any, bits: int = 8) -> np.ndarray:
    """Float image in [0, 1] → uint8/uint16 (rounded, clipped); ints pass through."""
    a = np.asarray(image)
    if a.dtype in (np.uint8, np.uint16):
        return a
    top = (1 << bits) - 1
    a = np.clip(np.nan_to_num(a.astype(np.float64), nan=0.0), 0.0, 1.0)
    return np.round(a * top).astype(np.uint8 if bits == 8 else np.uint16)


def save_png(path: str | os.PathLike, image: Any, bits: int = 8) -> Path:
    """Write an ``(H, W)`` grey or ``(H, W, 3)`` RGB image as PNG, atomically.

    Args:
        path: destination; parent folders are created.
        image: floats in [0, 1] (scaled to ``bits``) or uint8/uint16 as is.
        bits: 8 or 16, for float input.

    Returns:
        The written path.
    """
    import cv2

    if bits not in (8, 16):
        raise InputError("bits", f"must be 8 or 16, got {bits}")
    a = to_uint(image, bits)
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[-1] in (3, 4))):
        raise InputError("image", f"must be (H, W) or (H, W, 3|4), got shape {a.shape}")
    if a.ndim == 3:
        a = cv2.cvtColor(a, cv2.COLOR_RGB2BGR if a.shape[-1] == 3 else cv2.COLOR_RGBA2BGRA)
    ok, buf = cv2.imencode(".png", a)
    if not ok:
        raise InputError("image", "PNG encoding failed")
    return atomic_write_bytes(path, buf.tobytes())


def normals_to_rgb(normals_world: Any, R: Any) -> np.ndarray:
    """``(H, W, 3)`` world-frame unit normals → 8-bit RGB in camera ``R``'s frame.

    The usual ``(n + 1) / 2`` normal map with y and z flipped, so that normals
    pointing up on screen and towards the viewer are bright; NaN pixels are white.
    ``R`` is the ``(3, 3)`` world-to-camera rotation.
    """
    n = _np(normals_world, "normals_world").astype(np.float64)
    n = n @ np.asarray(R, dtype=np.float64).T * np.array([1.0, -1.0, -1.0])
    rgb = np.clip((n + 1.0) * 127.5, 0, 255)
    rgb[~np.isfinite(n).all(-1)] = 255
    return rgb.astype(np.uint8)


def shade_normals(normals_world: Any, R: Any, light_cam: Any = (-0.4, -0.5, -0.77)) -> np.ndarray:
    """Grey Lambert picture ``(H, W, 3)`` in [0, 1] of a world-frame normal map seen
    by camera ``R``, lit from ``light_cam`` (camera frame; default: upper left,
    towards the viewer); white where the normal is NaN (off the surface)."""
    n = _np(normals_world, "normals_world").astype(np.float64) @ np.asarray(R, np.float64).T
    light = np.asarray(light_cam, dtype=np.float64)
    light = light / np.linalg.norm(light)
    g = 0.15 + 0.85 * np.clip(n @ light, 0.0, 1.0)
    g = np.where(np.isfinite(n).all(-1), g, 1.0)
    return np.repeat(g[..., None], 3, axis=-1)
