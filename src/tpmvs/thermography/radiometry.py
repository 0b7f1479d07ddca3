"""From the loaded thermal values to band radiance, and the environment's radiance.

A loaded thermal modality holds ``value = gain · stored + offset`` (its pixel
``encoding``, docs/scene-format.md) in its ``image_units``. Those values are band
radiance when either

* ``image_units`` starts with ``W m^-2 sr^-1`` (the simulator; its band is read
  from the text, e.g. ``(8-14 um band radiance)``), or
* the modality has a ``radiometry`` entry ``{"gain": a, "offset": b, "band_um":
  [8, 14]}``: every polarizer image maps to radiance by ``L = a · value + b``
  (``tpmvs ingest`` learns it from a blackbody reference, docs/capture.md), or
* the user passes that map (``tpmvs thermography --radiometry A B``).

Otherwise the values are uncalibrated: the refractive index is still measured
(the DoLP does not depend on gain or offset) and the temperature is only relative.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from tpmvs.data.types import Modality
from tpmvs.errors import SceneError
from tpmvs.physics import LWIR_BAND
from tpmvs.polarimetry import stokes_from_polarizer_images

RADIANCE_UNITS = "W m^-2 sr^-1"


@dataclass(frozen=True)
class Radiometry:
    """How loaded values map to band radiance.

    Attributes:
        gain: ``L = gain · value + offset`` per polarizer image.
        offset: see ``gain``.
        band_m: sensor band ``(λ₁, λ₂)``, metres.
        absolute: False when the map is unknown (gain 1, offset 0 placeholders):
            temperatures are then relative only.
        source: where the map comes from (for the summary).
    """

    gain: float = 1.0
    offset: float = 0.0
    band_m: tuple[float, float] = LWIR_BAND
    absolute: bool = True
    source: str = "image_units"


def _band_from_units(units: str) -> tuple[float, float]:
    m = re.search(r"([0-9.]+)\s*-\s*([0-9.]+)\s*um", units)
    if not m:
        return LWIR_BAND
    lo, hi = float(m.group(1)) * 1e-6, float(m.group(2)) * 1e-6
    return (lo, hi) if 0 < lo < hi else LWIR_BAND


def scene_radiometry(
    modality: Modality, where: str = "scene.json", user: tuple[float, float] | None = None
) -> Radiometry:
    """The radiometric map of a thermal modality (see the module docstring).

    Args:
        modality: the loaded thermal modality.
        where: name of the file for error messages.
        user: ``(gain, offset)`` given by the user; wins over the scene's.

    Raises:
        SceneError: for a malformed ``radiometry`` entry.
    """
    meta = modality.meta or {}
    units = str(meta.get("image_units", ""))
    band = _band_from_units(units)
    entry = meta.get("radiometry")
    if entry is not None:
        if not isinstance(entry, dict):
            raise SceneError(where, "thermal.radiometry must be an object {gain, offset, band_um}")
        try:
            gain, offset = float(entry["gain"]), float(entry.get("offset", 0.0))
            if "band_um" in entry:
                lo, hi = (float(b) * 1e-6 for b in entry["band_um"])
                band = (lo, hi)
        except (KeyError, TypeError, ValueError) as e:
            raise SceneError(where, f"thermal.radiometry is malformed ({e})") from None
        if not (np.isfinite(gain) and gain > 0 and np.isfinite(offset) and 0 < band[0] < band[1]):
            raise SceneError(where, "thermal.radiometry needs gain > 0, a finite offset, 0<lo<hi")
    if user is not None:
        return Radiometry(float(user[0]), float(user[1]), band, True, "user (--radiometry)")
    if entry is not None:
        return Radiometry(gain, offset, band, True, str(entry.get("source", "scene.json")))
    if units.startswith(RADIANCE_UNITS):
        return Radiometry(1.0, 0.0, band, True, "image_units")
    return Radiometry(1.0, 0.0, band, False, f"none (image_units {units or 'unset'!r})")


def radiance_stokes(modality: Modality, rad: Radiometry) -> np.ndarray:
    """``(N, H, W, 3)`` float64 Stokes in radiance: the map applied to every polarizer
    image (linear, so ``gain`` scales the Stokes and ``offset`` adds an unpolarized
    term, computed through the same polarizer inversion as the reader's)."""
    s = np.asarray(modality.stokes, dtype=np.float64) * rad.gain
    if rad.offset != 0.0:
        angles = (
            modality.angles_rad
            if modality.angles_rad is not None
            else np.deg2rad([0.0, 45.0, 90.0, 135.0])
        )
        ext = (modality.meta or {}).get("polarizer_extinction_ratio")
        flat = np.full(len(angles), rad.offset)
        s = s + np.asarray(stokes_from_polarizer_images(flat, angles, extinction_ratio=ext))
    return s


def environment_radiance(s0: np.ndarray, masks: np.ndarray, margin: int = 3) -> float:
    """Median ``s0`` of the background (pixels farther than ``margin`` from every mask
    pixel): the radiance of the environment that the object reflects.

    Raises:
        SceneError: when no background pixel is left.
    """
    import cv2

    k = np.ones((2 * margin + 1, 2 * margin + 1), np.uint8)
    bg = np.stack([cv2.dilate(m.astype(np.uint8), k) == 0 for m in masks])
    vals = s0[bg]
    vals = vals[np.isfinite(vals)]
    if len(vals) == 0:
        raise SceneError("thermal", "no background pixel: cannot measure the environment")
    return float(np.median(vals))
