"""The ``mosaic`` entry of a modality in ``scene.json``: images that came from a
division-of-focal-plane (2×2 micro-polarizer) sensor.

A scene stores demosaiced polarizer images, never the raw mosaic: a real capture
must be undistorted, and resampling a raw mosaic would mix its four polarizer
angles, so demosaicing comes first (in ``tpmvs ingest`` and ``tpmvs simulate``).
The entry says how the images were made, and the reader checks that it agrees
with them::

    "mosaic": {"layout": [[90, 45], [135, 0]], "demosaic": "superpixel",
               "raw_width": 640, "raw_height": 512}
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from tpmvs.data.problems import Reporter
from tpmvs.errors import InputError


def check_mosaic_entry(
    entry: dict[str, Any], width: int, height: int, where: str, jpath: Path, rep: Reporter
) -> None:
    """Report every fault of ``entry["mosaic"]`` (absent: nothing to check).

    Checks the layout (2×2, four different angles mod 180°), the demosaicing
    (``superpixel``, ``centred`` or ``bilinear``), the raw size (even; half of it is
    the image size for ``superpixel`` and ``centred``, all of it for ``bilinear``) and that
    ``polarizer_angles_deg``, where given, are the layout's four angles.
    """
    from tpmvs.polarimetry.mosaic import DEMOSAIC_METHODS, layout_angles_deg, parse_layout

    mos = entry.get("mosaic")
    if mos is None:
        return
    name = f"{where}.mosaic"
    if not isinstance(mos, dict):
        rep.error(jpath, f"{name} must be an object (layout, demosaic, raw_width, raw_height)")
        return
    try:
        layout = parse_layout(mos.get("layout"), f"{name}.layout")
    except InputError as e:
        rep.error(jpath, str(e))
        layout = None
    method = mos.get("demosaic")
    if method not in DEMOSAIC_METHODS:
        rep.error(jpath, f"{name}.demosaic must be one of {DEMOSAIC_METHODS}, got {method!r}")
    raw = [mos.get(k) for k in ("raw_width", "raw_height")]
    if not all(
        isinstance(v, int) and not isinstance(v, bool) and v >= 2 and v % 2 == 0 for v in raw
    ):
        rep.error(jpath, f"{name}.raw_width and raw_height must be even pixel counts, got {raw}")
    elif method in DEMOSAIC_METHODS:
        f = 1 if method == "bilinear" else 2
        if (raw[0], raw[1]) != (f * width, f * height):
            rep.error(
                jpath,
                f"{name}: a {raw[0]}x{raw[1]} mosaic demosaiced by {method} gives "
                f"{raw[0] // f}x{raw[1] // f} images, but width x height is {width}x{height}",
            )
    deg = entry.get("polarizer_angles_deg")
    if layout is None or deg is None:
        return
    try:
        got = sorted(float(a) % 180.0 for a in deg)
    except (TypeError, ValueError):
        return  # the angles' own check reports it
    if len(got) != 4 or not np.allclose(got, layout_angles_deg(layout)):
        rep.error(
            jpath,
            f"{where}.polarizer_angles_deg {deg} are not the angles of {name}.layout "
            f"{[list(r) for r in layout]}",
        )
