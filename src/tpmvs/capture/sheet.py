"""Contact sheet of AoLP maps: one tile per view, for a glance at a whole capture."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

MARGIN = 8
"""Pixels kept around the object's bounding box in every tile."""


def _crop_box(masks: np.ndarray) -> tuple[slice, slice]:
    """Rows and columns of the box holding every view's object, plus a margin."""
    union = masks.any(axis=0)
    if not union.any():
        return slice(None), slice(None)
    rows, cols = np.flatnonzero(union.any(axis=1)), np.flatnonzero(union.any(axis=0))
    h, w = union.shape
    return (
        slice(max(rows[0] - MARGIN, 0), min(rows[-1] + MARGIN + 1, h)),
        slice(max(cols[0] - MARGIN, 0), min(cols[-1] + MARGIN + 1, w)),
    )


def contact_sheet(path: str | Path, stokes: np.ndarray, masks: np.ndarray, cols: int = 6) -> Path:
    """Write a PNG grid of AoLP (hue) × DoLP (value) tiles, masked, labelled by view.

    Every tile shows the same crop (the box round the objects of all views) with one
    DoLP scale for all views (the 99th percentile inside the masks), so tiles compare;
    a legend under the grid gives the hue directions and that scale.

    Args:
        path: output PNG (written atomically by ``tpmvs.polarimetry.save_png``).
        stokes: ``(N, H, W, 3)`` linear Stokes per view.
        masks: ``(N, H, W)`` bool object masks (outside is black).
        cols: tiles per row.

    Returns:
        The path written.
    """
    from tpmvs.polarimetry import aolp, aolp_dolp_to_rgb, dolp, dolp_scale, save_png
    from tpmvs.polarimetry.legend import polarization_legend

    rs, cs = _crop_box(masks)
    stokes, masks = stokes[:, rs, cs], masks[:, rs, cs]
    n, h, w = masks.shape
    d = dolp(stokes)
    vmax = dolp_scale(d[masks], None)
    cols = min(cols, n)
    rows = -(-n // cols)
    sheet = np.zeros((rows * (h + 2), cols * (w + 2), 3), np.uint8)
    scale = float(np.clip(max(h, w) / 320.0, 0.6, 2.0))
    for i in range(n):
        rgb = aolp_dolp_to_rgb(aolp(stokes[i]), d[i], vmax=vmax, mask=masks[i])
        tile = np.ascontiguousarray(np.round(255 * rgb).astype(np.uint8))
        org = (4, int(16 * scale))
        cv2.putText(tile, f"{i:03d}", org, cv2.FONT_HERSHEY_SIMPLEX, 0.5 * scale, (255,) * 3, 1)
        r, c = divmod(i, cols)
        sheet[r * (h + 2) : r * (h + 2) + h, c * (w + 2) : c * (w + 2) + w] = tile
    legend = polarization_legend(vmax)
    width = max(sheet.shape[1], legend.shape[1])
    out = np.zeros((sheet.shape[0] + legend.shape[0], width, 3), np.uint8)
    out[: sheet.shape[0], : sheet.shape[1]] = sheet
    out[sheet.shape[0] :, : legend.shape[1]] = legend
    return Path(save_png(path, out))
