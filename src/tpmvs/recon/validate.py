"""Checks of a modality before training, each naming the file and the fault."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tpmvs.data.types import Modality
from tpmvs.errors import SceneError
from tpmvs.render.views import split_scale_mat


def validate_modality(modality: Modality, root: Path | str, needs_aolp: bool = True) -> None:
    """Raise :class:`SceneError` if training on ``modality`` cannot work.

    Checks: scale_mat is an isotropic scale plus translation; masks, AoLP and
    cameras agree in number and size; no view has an empty mask; AoLP is finite
    inside the masks; every camera lies outside the unit sphere (normalised) and
    sees it in front of itself, overlapping the image.
    """
    base = Path(root) / modality.name
    cams_file = base / "cameras.npz"
    try:
        s, c = split_scale_mat(modality.scale_mat)
    except Exception as e:
        raise SceneError(cams_file, f"scale_mat: {e}") from e
    V = modality.n_views
    if V < 1:
        raise SceneError(cams_file, "no views")
    H, W = modality.height, modality.width
    masks = np.asarray(modality.masks)
    if masks.shape != (V, H, W):
        raise SceneError(base / "masks", f"masks have shape {masks.shape}, expected {(V, H, W)}")
    for i in range(V):
        if not masks[i].any():
            raise SceneError(base / "masks" / f"{i:03d}.png", "mask is empty: no object pixel")
    if needs_aolp:
        if modality.aolp is None:
            raise SceneError(base, "no AoLP maps (Stokes or polarizer images needed)")
        a = np.asarray(modality.aolp)
        if a.shape != (V, H, W):
            raise SceneError(base / "images", f"AoLP has shape {a.shape}, expected {(V, H, W)}")
        bad = [i for i in range(V) if not np.all(np.isfinite(a[i][masks[i]]))]
        if bad:
            raise SceneError(base / "images", f"non-finite AoLP inside the mask of views {bad}")
    for i, cam in enumerate(modality.cameras):
        fault = _sphere_fault(cam, s, c)
        if fault:
            raise SceneError(cams_file, f"world_mat_{i}: {fault}")


def _sphere_fault(cam, s: float, c: np.ndarray) -> str | None:
    """Why the camera does not see the unit sphere of ``x_world = s x + c`` (or None)."""
    if cam.width < 1 or cam.height < 1:
        return "image size must be positive"
    center = (cam.center - c) / s
    dist = float(np.linalg.norm(center))
    if dist <= 1.0:
        return f"camera lies inside the unit sphere of scale_mat (distance {dist:.3f})"
    xc = cam.R @ c + cam.t  # world position of the normalised origin, camera frame
    depth = xc[2] / s
    if depth <= 0:
        return "the unit sphere of scale_mat is behind the camera"
    u, v, _ = cam.K @ (xc / xc[2])
    r = cam.K[0, 0] / np.sqrt(max(depth**2 - 1.0, 1e-12))  # projected radius, pixels
    if u + r < 0 or u - r > cam.width - 1 or v + r < 0 or v - r > cam.height - 1:
        return "the unit sphere of scale_mat projects outside the image"
    return None
