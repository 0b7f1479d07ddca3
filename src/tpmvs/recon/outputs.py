"""Files a run writes besides the mesh: normal maps and their AoLP comparison."""

from __future__ import annotations

import io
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

    ``compare.png`` has one row per view: input AoLP (inside the mask), the AoLP
    the reconstruction predicts, and the angular difference (0 black, π/2 white).

    Returns:
        The folder written (``out_dir``).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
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
        rows.append(np.concatenate(row, axis=1))
    atomic_write_bytes(out_dir / "compare.png", _png_bytes(np.concatenate(rows, axis=0)))
    return out_dir
