"""A labelled legend for the AoLP/DoLP colour maps: what hue and brightness mean.

The maps themselves stay pixel-aligned with the input images; the legend is a
separate picture (``legend.png`` beside them, or a tile of a contact sheet).
"""

from __future__ import annotations

import cv2
import numpy as np

from tpmvs.errors import InputError
from tpmvs.polarimetry.colormap import aolp_dolp_key


def _text(img: np.ndarray, s: str, org: tuple[int, int], scale: float) -> None:
    cv2.putText(img, s, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)


def polarization_legend(vmax: float, height: int = 160) -> np.ndarray:
    """The key of the AoLP (hue) × DoLP (brightness) maps, with its scale written out.

    A disc in image axes (+u right, +v down): the hue at the rim in a direction is
    the colour of light polarized along that direction (AoLP measured from +u
    towards +v, period 180°); brightness grows from DoLP 0 at the centre to
    ``vmax`` at the rim (brighter pixels are clipped to it).

    Args:
        vmax: the DoLP drawn at full brightness (see
            :func:`tpmvs.polarimetry.colormap.dolp_scale`).
        height: picture height in pixels (the width is about 2.4 times it).

    Returns:
        ``(height, W, 3)`` uint8 RGB.
    """
    if not height >= 64:
        raise InputError("height", f"must be >= 64 pixels, got {height}")
    if not vmax > 0:
        raise InputError("vmax", f"must be a DoLP > 0, got {vmax}")
    scale = height / 160
    side = round(height * 0.7) | 1
    top = left = round(10 * scale)
    img = np.zeros((height, round(2.4 * height), 3), np.uint8)
    img[top : top + side, left : left + side] = np.round(255 * aolp_dolp_key(side))
    mid, end = top + side // 2, left + side
    cv2.arrowedLine(img, (end + 3, mid), (end + int(22 * scale), mid), (255, 255, 255), 1)
    _text(img, "+u", (end + int(4 * scale), mid - int(6 * scale)), 0.4 * scale)
    c = left + side // 2
    cv2.arrowedLine(img, (c, top + side + 2), (c, height - 2), (255, 255, 255), 1)
    _text(img, "+v", (c + int(5 * scale), height - int(5 * scale)), 0.4 * scale)
    x = end + int(34 * scale)
    lines = (
        "hue: AoLP (0-180 deg,",
        "  from +u to +v)",
        "brightness: DoLP",
        f"  0 centre, {vmax:.3g} rim",
    )
    for k, line in enumerate(lines):
        _text(img, line, (x, top + int((14 + 22 * k) * scale)), 0.42 * scale)
    return img
