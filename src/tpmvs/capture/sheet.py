"""Contact sheet of AoLP maps: one tile per view, for a glance at a whole capture."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def contact_sheet(path: str | Path, stokes: np.ndarray, masks: np.ndarray, cols: int = 6) -> Path:
    """Write a PNG grid of AoLP (hue) × DoLP (value) tiles, masked, labelled by view.

    Args:
        path: output PNG (written atomically by ``tpmvs.polarimetry.save_png``).
        stokes: ``(N, H, W, 3)`` linear Stokes per view.
        masks: ``(N, H, W)`` bool object masks (outside is black).
        cols: tiles per row.

    Returns:
        The path written.
    """
    from tpmvs.polarimetry import aolp, aolp_dolp_to_rgb, dolp, save_png

    n, h, w = masks.shape
    cols = min(cols, n)
    rows = -(-n // cols)
    sheet = np.zeros((rows * (h + 2), cols * (w + 2), 3), np.uint8)
    for i in range(n):
        d = dolp(stokes[i])
        vmax = float(np.percentile(d[masks[i]], 99)) if masks[i].any() else None
        rgb = aolp_dolp_to_rgb(aolp(stokes[i]), d, vmax=vmax, mask=masks[i])
        tile = np.ascontiguousarray(np.round(255 * rgb).astype(np.uint8))
        scale = max(h, w) / 320.0
        cv2.putText(
            tile,
            f"{i:03d}",
            (4, int(16 * scale)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.5 * scale,
            (255, 255, 255),
            1,
        )
        r, c = divmod(i, cols)
        sheet[r * (h + 2) : r * (h + 2) + h, c * (w + 2) : c * (w + 2) + w] = tile
    return Path(save_png(path, sheet))
