"""Memory bounds checked before work starts, so oversized input fails in a second
with the figure instead of an out-of-memory kill halfway through a run.

Two checks:

- :func:`check_memory`: an estimate of the bytes an operation will hold (from
  views V, height H, width W and channels) against a limit: by default 80 % of
  this machine's physical memory, or ``TPMVS_MAX_MEMORY_GB`` when set (set it
  higher to try anyway, lower to share the machine).
- :func:`check_image_header`: the pixel size an image file *declares* (PNG,
  TIFF, ``.npy`` headers, read without decoding) against the size expected for
  it, or against ``TPMVS_MAX_IMAGE_PIXELS`` (default 100 Mpx, 20x the largest
  polarization camera) where no size is known (raw capture frames). A 50 000 x
  50 000 PNG is refused from its 33-byte header, not after decoding 5 GB.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

from tpmvs.errors import SceneError

MEMORY_ENV = "TPMVS_MAX_MEMORY_GB"
PIXELS_ENV = "TPMVS_MAX_IMAGE_PIXELS"
DEFAULT_MAX_PIXELS = 100_000_000
RAM_SHARE = 0.8


def physical_memory() -> int | None:
    """Bytes of physical memory of this machine (None where unknown)."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def _env_number(name: str) -> float | None:
    text = os.environ.get(name)
    if not text:
        return None
    try:
        value = float(text)
    except ValueError:
        raise SceneError(f"${name}", f"must be a number, got {text!r}") from None
    if not value > 0:
        raise SceneError(f"${name}", f"must be positive, got {text!r}")
    return value


def memory_limit() -> tuple[int, str]:
    """The memory limit in bytes and where it comes from (for messages)."""
    gb = _env_number(MEMORY_ENV)
    if gb is not None:
        return int(gb * 2**30), f"${MEMORY_ENV}"
    ram = physical_memory()
    if ram is None:
        return 16 * 2**30, f"the default 16 GiB; set ${MEMORY_ENV} to change it"
    return int(RAM_SHARE * ram), (
        f"{100 * RAM_SHARE:.0f}% of this machine's {ram / 2**30:.1f} GiB; "
        f"set ${MEMORY_ENV} to change it"
    )


def check_memory(where: str | os.PathLike, nbytes: float, what: str) -> None:
    """Refuse an operation whose estimated memory ``nbytes`` exceeds the limit.

    Raises:
        SceneError: at ``where``, with the estimate and the limit in GiB.
    """
    limit, source = memory_limit()
    if nbytes > limit:
        raise SceneError(
            where,
            f"{what} would need about {_size(nbytes)} of memory, more than the "
            f"limit of {_size(limit)} ({source})",
        )


def _size(nbytes: float) -> str:
    return f"{nbytes / 2**30:.1f} GiB" if nbytes >= 2**30 else f"{nbytes / 2**20:.1f} MiB"


def image_header_shape(path: str | os.PathLike) -> tuple[int, int] | None:
    """``(height, width)`` an image file declares, read from its header only.

    PNG (IHDR), TIFF (first page) and ``.npy`` are understood; None for other
    formats or unreadable headers (the full reader then reports the fault).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    try:
        if suffix == ".png":
            with open(path, "rb") as f:
                head = f.read(24)
            if len(head) == 24 and head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
                w, h = struct.unpack(">II", head[16:24])
                return h, w
            return None
        if suffix in (".tif", ".tiff"):
            import tifffile

            with tifffile.TiffFile(path) as t:
                shape = t.pages[0].shape
        elif suffix == ".npy":
            import numpy as np

            shape = np.load(path, mmap_mode="r", allow_pickle=False).shape
        else:
            return None
    except Exception:  # the full reader names the fault
        return None
    return (int(shape[0]), int(shape[1])) if len(shape) >= 2 else None


def check_image_header(path: str | os.PathLike, expected_hw: tuple[int, int] | None = None) -> None:
    """Refuse an image whose header declares over 4x the pixels of ``expected_hw``
    (``(H, W)``), or, where none is expected, more than ``TPMVS_MAX_IMAGE_PIXELS``.
    (Smaller mismatches are decoded and reported by the readers' size checks.)

    Raises:
        SceneError: naming the file, its declared size and the bound.
    """
    hw = image_header_shape(path)
    if hw is None:
        return
    if expected_hw is not None:
        if hw[0] * hw[1] > 4 * expected_hw[0] * expected_hw[1]:
            raise SceneError(
                path,
                f"is {hw[1]}x{hw[0]} pixels, scene.json says {expected_hw[1]}x{expected_hw[0]} "
                "(refused before decoding)",
            )
        return
    cap = _env_number(PIXELS_ENV) or DEFAULT_MAX_PIXELS
    if hw[0] * hw[1] > cap:
        raise SceneError(
            path,
            f"is {hw[1]}x{hw[0]} = {hw[0] * hw[1] / 1e6:.0f} Mpx, more than the "
            f"{cap / 1e6:.0f} Mpx allowed for a frame (set ${PIXELS_ENV} to change it)",
        )


__all__ = [
    "check_image_header",
    "check_memory",
    "image_header_shape",
    "memory_limit",
    "physical_memory",
]
