"""File names of the ``tpmvs-scene/1`` folder (SPEC §2) and how pixel values are
stored, shared by the reader and the writer.

```
SCENE/scene.json
SCENE/<modality>/cameras.npz             world_mat_<i>, scale_mat_<i>
SCENE/<modality>/images/<iii>_<aaa>.<ext> kind "polarizer_angles"
SCENE/<modality>/stokes/<iii>.npy|.tiff   kind "stokes"
SCENE/<modality>/aolp/<iii>.png           kind "aolp_png" (MVAS style)
SCENE/<modality>/masks/<iii>.png
SCENE/gt/mesh.ply, gt/<modality>_normals/<iii>.npy
SCENE/gt/vertex_temperature_K.npy, gt/vertex_eta.npy   per vertex of gt/mesh.ply
```
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tpmvs.errors import InputError

MODALITIES = ("thermal", "visible")
KINDS = ("polarizer_angles", "stokes", "aolp_png")
AOLP_PNG_MAX = 65535  # MVAS: aolp = value * π / 65535


def view_tag(i: int) -> str:
    """Three-digit view number, ``7 -> "007"``."""
    return f"{i:03d}"


def angle_tag(angle_deg: float) -> str:
    """Polarizer angle in whole degrees, three digits, ``45.0 -> "045"``."""
    return f"{round(float(angle_deg)) % 1000:03d}"


def image_path(mod_dir: Path, i: int, angle_deg: float, ext: str) -> Path:
    return mod_dir / "images" / f"{view_tag(i)}_{angle_tag(angle_deg)}.{ext}"


def mask_path(mod_dir: Path, i: int) -> Path:
    return mod_dir / "masks" / f"{view_tag(i)}.png"


def stokes_path(mod_dir: Path, i: int, ext: str = "npy") -> Path:
    return mod_dir / "stokes" / f"{view_tag(i)}.{ext}"


def aolp_path(mod_dir: Path, i: int) -> Path:
    return mod_dir / "aolp" / f"{view_tag(i)}.png"


def normals_path(root: Path, modality: str, i: int) -> Path:
    return root / "gt" / f"{modality}_normals" / f"{view_tag(i)}.npy"


GT_VERTEX_FILES = {
    "vertex_temperature_K": "vertex_temperature_K.npy",
    "vertex_eta": "vertex_eta.npy",
}
"""``GroundTruth`` attribute -> file in ``gt/``: one value per vertex of ``gt/mesh.ply``."""


@dataclass(frozen=True)
class Encoding:
    """How the images of a ``polarizer_angles`` modality are stored.

    ``value = gain * stored + offset`` in the modality's ``image_units``.

    Attributes:
        file: ``"tiff"`` or ``"png"``.
        dtype: ``"float32"`` (TIFF only), ``"uint16"`` or ``"uint8"``.
        gain: physical units per count (1 for float32).
        offset: physical value at count 0.
        bits: significant bits of the counts (e.g. 14 for a 14-bit camera).
    """

    file: str
    dtype: str
    gain: float = 1.0
    offset: float = 0.0
    bits: int = 0

    @property
    def max_count(self) -> int:
        return 2**self.bits - 1

    def decode(self, stored: np.ndarray) -> np.ndarray:
        """Stored pixels -> float32 physical values."""
        if self.dtype == "float32":
            return stored.astype(np.float32, copy=False)
        return (self.gain * stored.astype(np.float64) + self.offset).astype(np.float32)

    def encode(self, values: np.ndarray) -> np.ndarray:
        """Float physical values -> stored pixels (counts rounded and clipped)."""
        if self.dtype == "float32":
            return np.asarray(values, dtype=np.float32)
        counts = np.rint((np.asarray(values, np.float64) - self.offset) / self.gain)
        return np.clip(counts, 0, self.max_count).astype(self.dtype)

    def n_clipped(self, values: np.ndarray) -> int:
        """How many of ``values`` fall outside the count range (0 for float32)."""
        if self.dtype == "float32":
            return 0
        counts = np.rint((np.asarray(values, np.float64) - self.offset) / self.gain)
        return int(np.sum((counts < 0) | (counts > self.max_count)))

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {"file": self.file, "dtype": self.dtype}
        if self.dtype != "float32":
            d.update(gain=self.gain, offset=self.offset, bits=self.bits)
        return d


def default_encoding(modality: str) -> Encoding:
    """Thermal: float32 TIFF radiance; visible: 16-bit PNG, value = counts / 65535."""
    if modality == "visible":
        return Encoding("png", "uint16", gain=1.0 / 65535, offset=0.0, bits=16)
    return Encoding("tiff", "float32")


def parse_encoding(modality: str, entry: Any, name: str = "encoding") -> Encoding:
    """The ``encoding`` entry of a modality in ``scene.json`` (absent: the default).

    Raises:
        InputError: on an unknown file type or dtype, a float PNG, a non-positive
            gain or a bit depth beyond the dtype.
    """
    if entry is None:
        return default_encoding(modality)
    if not isinstance(entry, dict):
        raise InputError(name, f"must be an object, got {entry!r}")
    file, dtype = entry.get("file", "tiff"), entry.get("dtype", "float32")
    if file not in ("tiff", "png"):
        raise InputError(name, f"file must be 'tiff' or 'png', got {file!r}")
    if dtype not in ("float32", "uint16", "uint8"):
        raise InputError(name, f"dtype must be float32, uint16 or uint8, got {dtype!r}")
    if dtype == "float32":
        if file == "png":
            raise InputError(name, "PNG cannot hold float32 pixels; use tiff")
        return Encoding(file, dtype)
    full = 8 * np.dtype(dtype).itemsize
    try:
        gain, offset = float(entry.get("gain", 1.0)), float(entry.get("offset", 0.0))
        bits = int(entry.get("bits", full))
    except (TypeError, ValueError) as e:
        raise InputError(name, f"gain, offset and bits must be numbers ({e})") from None
    if not (np.isfinite(gain) and gain > 0 and np.isfinite(offset)):
        raise InputError(name, f"gain must be positive and finite, offset finite: {entry}")
    if not 1 <= bits <= full:
        raise InputError(name, f"bits must be in [1, {full}] for {dtype}, got {bits}")
    return Encoding(file, dtype, gain, offset, bits)
