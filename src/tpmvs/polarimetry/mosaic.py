"""Demosaicing of division-of-focal-plane polarization sensors (2×2 super-pixels).

A polarization sensor puts a micro-polarizer on every pixel, repeating a 2×2
pattern of four angles. ``layout[r][c]`` is the polarizer angle in degrees of
the pixel at (row r, column c) of each super-pixel; the default is the Sony
IMX250MZR pattern ``[[90, 45], [135, 0]]`` (row 0: 90° then 45°).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from tpmvs.errors import InputError

IMX250MZR_LAYOUT: tuple[tuple[int, int], tuple[int, int]] = ((90, 45), (135, 0))


class Demosaiced(NamedTuple):
    """Images of one polarizer angle each, channels-last, angles ascending."""

    images: np.ndarray  # (H/2, W/2, 4) or (H, W, 4) for "bilinear"
    angles_rad: np.ndarray  # (4,)


def _check_layout(layout: Sequence[Sequence[float]]) -> np.ndarray:
    try:
        lay = np.asarray(layout, dtype=np.float64)
    except (TypeError, ValueError):
        lay = np.zeros(0)
    if lay.shape != (2, 2) or not np.all(np.isfinite(lay)):
        raise InputError("layout", f"must be 2×2 polarizer angles in degrees, got {layout!r}")
    if len(np.unique(np.round(lay % 180.0, 6))) != 4:
        raise InputError("layout", f"needs 4 different angles mod 180°, got {layout!r}")
    return lay


def _bilinear(plane: np.ndarray, r: int, c: int) -> np.ndarray:
    """Full-resolution plane from the samples at rows r::2, columns c::2."""
    from scipy import ndimage

    sparse = np.zeros_like(plane)
    weight = np.zeros_like(plane)
    sparse[r::2, c::2] = plane[r::2, c::2]
    weight[r::2, c::2] = 1.0
    k = np.array([[0.25, 0.5, 0.25], [0.5, 1.0, 0.5], [0.25, 0.5, 0.25]])
    num = ndimage.convolve(sparse, k, mode="mirror")
    den = ndimage.convolve(weight, k, mode="mirror")
    return num / den


CENTRED_NOISE_SHARE = float(np.sqrt(9**2 + 3**2 + 3**2 + 1**2) / 16)
"""Noise std of a ``centred`` angle image, as a share of the raw pixels' (0.625): each
is a weighted sum of four independent raw pixels. Its ``s0`` keeps the raw noise."""


def _centred(plane: np.ndarray, r: int, c: int) -> np.ndarray:
    """``(H/2, W/2)`` values of the samples at rows r::2, columns c::2, interpolated
    to every block centre: the block's own sample weighs 9/16, the nearest samples
    across the block's two far sides 3/16 each, the one across its far corner 1/16.
    At the frame's border the missing neighbour is the sample itself mirrored
    across the centre, i.e. the block's own (no extrapolation)."""
    own = plane[r::2, c::2]
    h, w = own.shape
    # the block centre lies towards row 1 - r and column 1 - c from the sample
    dr, dc = (1 if r == 0 else -1), (1 if c == 0 else -1)
    rows = np.clip(np.arange(h) + dr, 0, h - 1)
    cols = np.clip(np.arange(w) + dc, 0, w - 1)
    across_r, across_c = own[rows], own[:, cols]
    corner = own[rows][:, cols]
    return (9 * own + 3 * across_r + 3 * across_c + corner) / 16.0


def demosaic(
    raw: Any,
    layout: Sequence[Sequence[float]] = IMX250MZR_LAYOUT,
    method: str = "superpixel",
) -> Demosaiced:
    """Split a raw polarization mosaic into one image per polarizer angle.

    Args:
        raw: ``(H, W)`` raw frame (any real dtype; H and W even).
        layout: 2×2 polarizer angles in degrees, ``layout[row][col]``.
        method: ``"superpixel"`` (each 2×2 block → one pixel; no interpolation,
            images ``(H/2, W/2, 4)``, pixel centres at block centres),
            ``"centred"`` (the same pixels, but every angle interpolated to the block
            centre from its own samples, see below) or ``"bilinear"`` (full
            resolution ``(H, W, 4)``, native samples kept).

    A super-pixel's four samples lie half a raw pixel from its centre, each on its own
    side. Where the radiance changes across the block, ``superpixel`` reads that
    change as polarization: to first order the false ``(s1, s2)`` is the gradient of
    ``s0`` times the samples' offsets (14° of mean AoLP error at edges, 2° inside,
    noise-free, ``benchmarks/results/mosaic.md``). ``centred`` takes each angle at the
    block centre by bilinear interpolation of its own lattice (weights 9/16, 3/16,
    3/16, 1/16 on the four nearest samples of that angle; the mean over the block of
    ``bilinear``'s four values). The four interpolants are point reflections of one
    another, so a linear change of radiance cancels in ``s1`` and ``s2``: the
    first-order false polarization is gone. The intensity is not interpolated: all
    four images are shifted by one common amount so that ``s0`` is the block's own,
    as with ``superpixel`` (a common shift is the s0 column of the Stokes fit, so it
    moves ``s0`` only). Masks, temperatures and edges in ``s0`` stay as sharp as the
    sensor's blocks; only the polarization spans 2×2 super-pixels.
    """
    x = np.asarray(raw.detach().cpu() if hasattr(raw, "detach") else raw)
    if x.ndim != 2:
        raise InputError("raw", f"must be a 2-D (H, W) mosaic, got shape {x.shape}")
    if x.shape[0] % 2 or x.shape[1] % 2 or min(x.shape) < 2:
        raise InputError("raw", f"height and width must be even and ≥ 2, got {x.shape}")
    x = x.astype(np.float64)
    if not np.all(np.isfinite(x)):
        raise InputError("raw", f"has {int((~np.isfinite(x)).sum())} non-finite pixel(s)")
    lay = _check_layout(layout)
    cells = sorted((lay[r, c] % 180.0, r, c) for r in range(2) for c in range(2))
    if method == "superpixel":
        planes = [x[r::2, c::2] for _, r, c in cells]
    elif method == "bilinear":
        planes = [_bilinear(x, r, c) for _, r, c in cells]
    elif method == "centred":
        planes = [_centred(x, r, c) for _, r, c in cells]
        # the least-squares s0 of the four angles is row 0 of the fit's pseudo-inverse;
        # adding ½ Δs0 to every image is A·(Δs0, 0, 0): it moves s0 by Δs0, s1 and s2 not
        a2 = 2 * np.deg2rad([a for a, _, _ in cells])
        row0 = np.linalg.pinv(0.5 * np.stack([np.ones(4), np.cos(a2), np.sin(a2)], -1))[0]
        own = sum(w * x[r::2, c::2] for w, (_, r, c) in zip(row0, cells))
        shift = 0.5 * (own - sum(w * p for w, p in zip(row0, planes)))
        planes = [p + shift for p in planes]
    else:
        raise InputError("method", f"must be one of {', '.join(DEMOSAIC_METHODS)}, got {method!r}")
    angles = np.deg2rad([a for a, _, _ in cells])
    return Demosaiced(np.stack(planes, axis=-1), angles)


def mosaic(images: Any, layout: Sequence[Sequence[float]] = IMX250MZR_LAYOUT) -> np.ndarray:
    """Inverse of superpixel :func:`demosaic`: ``(h, w, 4)`` (angles ascending) →
    ``(2h, 2w)`` raw mosaic with the given layout. Used to build test frames."""
    im = np.asarray(images, dtype=np.float64)
    if im.ndim != 3 or im.shape[-1] != 4:
        raise InputError("images", f"must be (h, w, 4), got shape {im.shape}")
    lay = _check_layout(layout)
    cells = sorted((lay[r, c] % 180.0, r, c) for r in range(2) for c in range(2))
    raw = np.empty((2 * im.shape[0], 2 * im.shape[1]))
    for k, (_, r, c) in enumerate(cells):
        raw[r::2, c::2] = im[..., k]
    return raw


LAYOUT_NAMES: dict[str, tuple[tuple[int, int], tuple[int, int]]] = {"IMX250MZR": IMX250MZR_LAYOUT}
DEMOSAIC_METHODS = ("superpixel", "centred", "bilinear")


def parse_layout(layout: Any, name: str = "layout") -> tuple[tuple[float, float], ...]:
    """A layout given by name (``"IMX250MZR"``) or as 2×2 angles in degrees → the
    2×2 tuple of floats.

    Raises:
        InputError: naming ``name`` for an unknown name, a shape other than 2×2, a
            non-finite angle or fewer than 4 different angles mod 180°.
    """
    if isinstance(layout, str):
        if layout not in LAYOUT_NAMES:
            raise InputError(
                name, f"unknown layout {layout!r}: give {sorted(LAYOUT_NAMES)} or 2x2 angles"
            )
        layout = LAYOUT_NAMES[layout]
    try:
        lay = _check_layout(layout)
    except InputError as e:
        raise InputError(name, e.fault) from None
    return tuple(tuple(float(a) for a in row) for row in lay)


def layout_angles_deg(layout: Sequence[Sequence[float]]) -> list[float]:
    """The four polarizer angles of a layout, mod 180° and ascending (the channel
    order of :func:`demosaic`)."""
    lay = _check_layout(layout)
    return sorted(float(a % 180.0) for a in lay.ravel())


def sample_mosaic(images: Any, layout: Sequence[Sequence[float]] = IMX250MZR_LAYOUT) -> np.ndarray:
    """The raw frame a mosaic sensor records from full-resolution polarizer images.

    Each pixel keeps only the channel of its own micro-polarizer: pixel (v, u)
    takes the angle ``layout[v % 2][u % 2]``. Unlike :func:`mosaic` (which spreads
    one super-pixel over a 2×2 block), the four samples of a super-pixel come from
    four different pixels of ``images``.

    Args:
        images: ``(H, W, 4)`` images behind an ideal polarizer at the layout's angles
            in ascending order mod 180° (:func:`layout_angles_deg`); H and W even.
        layout: 2×2 polarizer angles in degrees.

    Returns:
        ``(H, W)`` float64 raw mosaic.
    """
    im = np.asarray(images, dtype=np.float64)
    if im.ndim != 3 or im.shape[-1] != 4 or im.shape[0] % 2 or im.shape[1] % 2:
        raise InputError("images", f"must be (H, W, 4) with H and W even, got shape {im.shape}")
    lay = _check_layout(layout)
    cells = sorted((lay[r, c] % 180.0, r, c) for r in range(2) for c in range(2))
    raw = np.empty(im.shape[:2])
    for k, (_, r, c) in enumerate(cells):
        raw[r::2, c::2] = im[r::2, c::2, k]
    return raw
