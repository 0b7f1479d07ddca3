"""The counts → band-radiance map of a real thermal camera, learned at ingest.

``capture.json``'s ``thermal.radiometry`` either gives the map (``{"gain": a,
"offset": b}``: radiance of one polarizer image ``= a · value + b``) or lists
references of known temperature seen by the camera (docs/capture.md):

* a region ``[x0, y0, x1, y1]`` (pixels of the written thermal images, ``x1``,
  ``y1`` exclusive, the same in every view: a blackbody patch fixed beside the
  turntable) at ``t_K`` with ``emissivity`` (default 1), reflecting ``t_ambient_K``;
* ``{"background": true, "t_K": T}``: the room itself, seen by every pixel
  outside the object's masks.

An unpolarized reference of radiance ``L`` reads ``½ L`` behind an ideal
polarizer, so with the mean value ``c_k`` of reference ``k`` (over its pixels,
views and polarizer angles) the map is the least-squares line through
``(c_k, ½ L_k)``. Two references of different temperature are needed. The
result goes into ``scene.json`` as ``thermal.radiometry`` (docs/scene-format.md),
which ``tpmvs thermography`` reads.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from tpmvs.errors import SceneError
from tpmvs.physics import band_radiance


def _number(x: Any, where: Path, what: str, positive: bool = True) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not np.isfinite(x):
        raise SceneError(where, f"thermal.radiometry: {what} must be a number, got {x!r}")
    if positive and not x > 0:
        raise SceneError(where, f"thermal.radiometry: {what} must be > 0, got {x!r}")
    return float(x)


def learn_radiometry(
    entry: Any, images: np.ndarray, masks: np.ndarray, where: Path
) -> dict[str, Any] | None:
    """The ``radiometry`` entry of the scene's thermal modality, or None without one.

    Args:
        entry: ``capture.json``'s ``thermal.radiometry`` (None: no calibration).
        images: ``(N, H, W, A)`` ideal-polarizer thermal images as written.
        masks: ``(N, H, W)`` object masks (for a background reference).
        where: ``capture.json`` (named in errors).

    Raises:
        SceneError: for a malformed entry, a region outside the images, fewer than
            two references of different temperature, or a non-increasing map.
    """
    if entry is None:
        return None
    if not isinstance(entry, dict):
        raise SceneError(where, "thermal.radiometry must be an object")
    band = entry.get("band_um", [8, 14])
    if not (isinstance(band, list) and len(band) == 2):
        raise SceneError(where, f"thermal.radiometry.band_um must be [lo, hi], got {band!r}")
    lo, hi = (_number(b, where, "band_um") for b in band)
    if not lo < hi:
        raise SceneError(where, f"thermal.radiometry.band_um needs lo < hi, got {band!r}")
    out: dict[str, Any] = {"band_um": [lo, hi]}
    if "gain" in entry:
        out["gain"] = _number(entry["gain"], where, "gain")
        out["offset"] = _number(entry.get("offset", 0.0), where, "offset", positive=False)
        out["source"] = "capture.json (given)"
        return out
    refs = entry.get("references")
    if not isinstance(refs, list) or len(refs) < 2:
        raise SceneError(where, "thermal.radiometry needs 'gain' or at least two 'references'")
    t_amb = _number(entry.get("t_ambient_K", 296.15), where, "t_ambient_K")
    N, H, W, _ = images.shape
    mean_img = images.mean(-1)
    xs, ys, used = [], [], []
    for k, ref in enumerate(refs):
        if not isinstance(ref, dict):
            raise SceneError(where, f"thermal.radiometry.references[{k}] must be an object")
        t = _number(ref.get("t_K"), where, f"references[{k}].t_K")
        eps = _number(ref.get("emissivity", 1.0), where, f"references[{k}].emissivity")
        if eps > 1:
            raise SceneError(where, f"thermal.radiometry.references[{k}].emissivity must be <= 1")
        if ref.get("background"):
            import cv2

            k5 = np.ones((7, 7), np.uint8)
            bg = np.stack([cv2.dilate(m.astype(np.uint8), k5) == 0 for m in masks])
            vals = mean_img[bg]
        else:
            reg = ref.get("region")
            if not (isinstance(reg, list) and len(reg) == 4):
                raise SceneError(where, f"references[{k}].region must be [x0, y0, x1, y1]")
            x0, y0, x1, y1 = (int(_number(r, where, "region", positive=False)) for r in reg)
            if not (0 <= x0 < x1 <= W and 0 <= y0 < y1 <= H):
                raise SceneError(
                    where, f"references[{k}].region {reg} is not inside the {W}x{H} images"
                )
            views = ref.get("views", list(range(N)))
            if not all(isinstance(v, int) and 0 <= v < N for v in views):
                raise SceneError(where, f"references[{k}].views must be view indices < {N}")
            vals = mean_img[views, y0:y1, x0:x1]
        vals = vals[np.isfinite(vals)]
        if len(vals) == 0:
            raise SceneError(where, f"thermal.radiometry.references[{k}] covers no pixel")
        L = eps * float(band_radiance(t, lo * 1e-6, hi * 1e-6)) + (1 - eps) * float(
            band_radiance(t_amb, lo * 1e-6, hi * 1e-6)
        )
        xs.append(float(np.median(vals)))
        ys.append(0.5 * L)  # behind an ideal polarizer
        used.append(
            {
                "t_K": t,
                "emissivity": eps,
                "value": xs[-1],
                "pixels": len(vals),
                "background": bool(ref.get("background", False)),
            }
        )
    x, y = np.asarray(xs), np.asarray(ys)
    if np.ptp(x) <= 1e-9 * max(np.abs(x).max(), 1.0) or np.ptp(y) == 0:
        raise SceneError(where, "thermal.radiometry: the references need different temperatures")
    gain, offset = np.polyfit(x, y, 1)
    if not gain > 0:
        raise SceneError(
            where,
            "thermal.radiometry: the hotter reference does not read higher: check regions and t_K",
        )
    resid = y - (gain * x + offset)
    out.update(
        gain=float(gain),
        offset=float(offset),
        references=used,
        rms_radiance=float(np.sqrt(np.mean(resid**2))),
        source="tpmvs ingest: references of known temperature",
    )
    return out
