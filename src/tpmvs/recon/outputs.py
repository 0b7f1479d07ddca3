"""Files a run writes besides the mesh: normal maps and their AoLP comparison."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from tpmvs.data.types import Modality
from tpmvs.geometry import normal_azimuth
from tpmvs.polarimetry.colormap import aolp_to_rgb, normals_to_rgb
from tpmvs.recon.checkpoint import atomic_write_bytes


def _png_bytes(rgb: np.ndarray) -> bytes:
    import matplotlib.image

    buf = io.BytesIO()
    matplotlib.image.imsave(buf, np.clip(rgb, 0, 1), format="png")
    return buf.getvalue()


def predicted_aolp(normals: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Thermal AoLP a normal map predicts (SPEC §1: AoLP = φ of the camera-frame normal).

    Args:
        normals: ``(H, W, 3)`` world-frame normals (NaN off the surface).
        R: ``(3, 3)`` world-to-camera rotation.
    """
    return normal_azimuth(normals @ R.T)


def write_normal_maps(out_dir: Path, normals: np.ndarray, modality: Modality) -> Path:
    """Write ``<iii>.npy`` (world normals, NaN off), ``<iii>.png`` and ``compare.png``.

    ``compare.png`` shows, for every view, the input AoLP (inside the mask), the
    AoLP the reconstruction predicts and their angular difference (0 black, π/2
    white) side by side, cropped to the object; the views are tiled in a roughly
    square grid, row-major.

    Returns:
        The folder written (``out_dir``).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    crop = _object_box(np.asarray(modality.masks, dtype=bool) | np.isfinite(normals[..., 0]))
    for i, n in enumerate(normals):
        buf = io.BytesIO()
        np.save(buf, n.astype(np.float32))
        atomic_write_bytes(out_dir / f"{i:03d}.npy", buf.getvalue())
        atomic_write_bytes(
            out_dir / f"{i:03d}.png", _png_bytes(normals_to_rgb(n, modality.cameras[i].R) / 255.0)
        )
        valid = np.isfinite(n[..., 0])
        mask = np.asarray(modality.masks[i], dtype=bool)
        pred = predicted_aolp(n, modality.cameras[i].R)
        row = [aolp_to_rgb(pred, valid)]
        if modality.aolp is not None:
            obs = np.asarray(modality.aolp[i])
            diff = np.abs((pred - obs + np.pi / 2) % np.pi - np.pi / 2) / (np.pi / 2)
            both = valid & mask
            row = [
                aolp_to_rgb(obs, mask),
                row[0],
                np.where(both, np.nan_to_num(diff), 0)[..., None].repeat(3, -1),
            ]
        rows.append(np.concatenate([r[crop] for r in row], axis=1))
    atomic_write_bytes(out_dir / "compare.png", _png_bytes(tile(rows)))
    return out_dir


def _object_box(masks: np.ndarray, margin: int = 8) -> tuple[slice, slice]:
    """Rows and columns of the ``(V, H, W)`` masks' union, plus ``margin`` pixels."""
    any_view = masks.any(0)
    if not any_view.any():
        return slice(None), slice(None)
    ys, xs = np.nonzero(any_view)
    H, W = any_view.shape
    return (
        slice(max(ys.min() - margin, 0), min(ys.max() + margin + 1, H)),
        slice(max(xs.min() - margin, 0), min(xs.max() + margin + 1, W)),
    )


def tile(panels: list[np.ndarray], gutter: int = 4) -> np.ndarray:
    """Tile equally sized ``(h, w, 3)`` panels row-major into a roughly square grid,
    separated by grey gutters; empty cells stay black."""
    n = len(panels)
    h, w = panels[0].shape[:2]
    cols = max(1, min(n, round(math.sqrt(n * h / w))))
    rows = -(-n // cols)
    out = np.full((rows * (h + gutter) - gutter, cols * (w + gutter) - gutter, 3), 0.5)
    for k in range(rows * cols):
        r, c = divmod(k, cols)
        y, x = r * (h + gutter), c * (w + gutter)
        out[y : y + h, x : x + w] = panels[k] if k < n else 0.0
    return out
