"""An analytic sphere scene in memory: cameras, masks and exact AoLP.

Needs no simulator and no files, so the trainer's tests and smoke runs can
start from a scene whose every pixel is known in closed form. The AoLP is the
thermal convention of SPEC §1 (AoLP = φ, the camera-frame normal azimuth); the
Stokes vectors carry a DoLP that grows with the zenith angle.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tpmvs.data.types import Modality, Scene
from tpmvs.geometry import normal_azimuth, pixel_grid, pixel_rays, turntable_cameras


def sphere_scene(
    n_views: int = 8,
    width: int = 64,
    height: int = 48,
    radius: float = 0.05,
    center: tuple[float, float, float] = (0.01, -0.02, 0.03),
    normalized_radius: float = 0.55,
    distance: float = 0.3,
    elevation_deg: float = 25.0,
    fill: float = 0.6,
) -> Scene:
    """A sphere of ``radius`` (scene units) at ``center`` seen by a turntable.

    Args:
        n_views: number of views.
        width, height: image size in pixels.
        radius: world radius of the sphere.
        center: world centre of the sphere (also the turntable target).
        normalized_radius: the sphere's radius in normalised coordinates, which
            fixes ``scale_mat`` (``x_world = s x + c`` with ``s = radius / this``).
        distance: camera distance from the centre.
        elevation_deg: camera elevation.
        fill: fraction of the image height the sphere spans.

    Returns:
        A :class:`Scene` with a ``thermal`` modality (masks, ``stokes``, ``aolp``).
    """
    c = np.asarray(center, dtype=np.float64)
    f = fill * height / 2 / np.tan(np.arcsin(radius / distance))
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    cams = turntable_cameras(n_views, distance, elevation_deg, K, width, height, target=c)
    uv = pixel_grid(width, height)
    masks, stokes, aolp = [], [], []
    for cam in cams:
        o, d = pixel_rays(uv, cam.K, cam.R, cam.t)
        oc = o - c
        b = (oc * d).sum(-1)
        disc = b * b - ((oc * oc).sum(-1) - radius**2)
        hit = disc > 0
        t = -b - np.sqrt(np.clip(disc, 0, None))
        n = (oc + t[..., None] * d) / radius
        n_cam = n @ cam.R.T
        phi = np.where(hit, normal_azimuth(n_cam), 0.0)
        cos_theta = np.clip(-(n * d).sum(-1), 0, 1)
        rho = np.where(hit, 0.2 * (1 - cos_theta**2), 0.0)
        s = np.stack([np.ones_like(phi), rho * np.cos(2 * phi), rho * np.sin(2 * phi)], -1)
        masks.append(hit)
        stokes.append(s)
        aolp.append(phi)
    S = np.eye(4)
    S[:3, :3] *= radius / normalized_radius
    S[:3, 3] = c
    modality = Modality(
        name="thermal",
        cameras=cams,
        scale_mat=S,
        masks=np.stack(masks),
        stokes=np.stack(stokes).astype(np.float32),
        aolp=np.stack(aolp).astype(np.float32),
        kind="stokes",
    )
    meta = {"format": "tpmvs-scene/1", "units": "m", "synthetic": "sphere"}
    return Scene(root=Path("<sphere>"), meta=meta, thermal=modality)
