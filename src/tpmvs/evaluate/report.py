"""Atomic writers for evaluation outputs: ``metrics.json`` and PNG maps."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from tpmvs._atomic import atomic_path, atomic_write_json
from tpmvs.polarimetry.colormap import normals_to_rgb

__all__ = ["normals_to_rgb", "save_error_map", "save_figure", "write_json"]


def write_json(path: str | Path, data: dict[str, Any]) -> Path:
    """Write ``data`` as indented JSON atomically (NaN and inf become ``null``)."""
    return atomic_write_json(path, data)


def save_figure(fig: Any, path: str | Path, dpi: int = 100) -> Path:
    """Save a matplotlib figure atomically and close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi, format=path.suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
    return path


def save_error_map(
    path: str | Path, error_deg: np.ndarray, vmax: float = 45.0, title: str | None = None
) -> Path:
    """Write an ``(H, W)`` angular error map (degrees, NaN = not compared) as a PNG
    with a colour bar in degrees; pixels off the object are white."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    h, w = error_deg.shape
    fig, ax = plt.subplots(figsize=(max(3.0, 4.0 * w / h) + 1.0, 4.0))
    cmap = matplotlib.colormaps["jet"].with_extremes(bad="white")
    im = ax.imshow(np.ma.masked_invalid(error_deg), cmap=cmap, vmin=0.0, vmax=vmax)
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=10)
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="angular error (deg)")
    fig.tight_layout()
    return save_figure(fig, path)
