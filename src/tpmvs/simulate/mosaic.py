"""The single-shot thermal polarization camera: a division-of-focal-plane (DoFP) sensor.

A micro-polarizer sits on every pixel of the focal-plane array, repeating the 2×2
pattern ``SimConfig.mosaic_layout``. One frame holds all four angles, but the four
samples of a super-pixel look through four different pixels, so near an edge (an
occluding contour, a crease, a highlight) they see four different surface points:
the instantaneous-field-of-view (IFOV) error of these cameras.

The render follows the sensor: one ray per sub-pixel through its own pixel centre
(``SimConfig.sensor`` is the raw array), the sub-pixel's own polarizer in front of
it, then the same temporal noise as the rotating polarizer's (one frame, NETD per
pixel), then demosaicing (:func:`tpmvs.polarimetry.mosaic.demosaic`):

* ``"superpixel"``: each 2×2 block → one pixel at the block centre; the scene's
  camera has half the raw resolution, ``f' = f/2``, ``c' = (c − ½)/2``;
* ``"centred"``: the same pixels and camera, each angle interpolated to the block
  centre from its own samples (no first-order false polarization);
* ``"bilinear"``: each angle interpolated to every pixel; the scene's camera is the
  raw one.

Masks and ground-truth normals are those of one ray through each output pixel's
centre, as for the rotating polarizer: the silhouette is geometry, the IFOV error
lives in the polarization images only. The scene is written as polarizer images
(kind ``polarizer_angles``) with a ``mosaic`` entry saying how they were made.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from tpmvs.geometry import Camera
from tpmvs.polarimetry import polarizer_images_from_stokes, stokes_from_polarizer_images
from tpmvs.polarimetry.mosaic import demosaic, layout_angles_deg, sample_mosaic
from tpmvs.simulate.config import SimConfig
from tpmvs.simulate.raycast import MeshCaster
from tpmvs.simulate.thermal import ThermalView, noise_sigma, render_thermal_view


def output_angles_rad(config: SimConfig) -> np.ndarray:
    """``(A,)`` polarizer angles of the scene's images: the layout's four, ascending,
    for a mosaic camera; ``config.angles_deg`` for a rotating polarizer."""
    if not config.thermal_mosaic:
        return config.angles_rad
    return np.deg2rad(layout_angles_deg(config.mosaic_layout))


def output_camera(raw: Camera, config: SimConfig) -> Camera:
    """The camera of the demosaiced images of a mosaic sensor whose raw camera is ``raw``.

    Superpixel: the pixel (u', v') is the centre of raw pixels (2u'..2u'+1, 2v'..2v'+1),
    i.e. raw ``(2u' + ½, 2v' + ½)`` (SPEC §1 pixel centres). Bilinear: ``raw`` itself.
    """
    if not config.thermal_mosaic or config.mosaic_demosaic == "bilinear":
        return raw
    S = np.array([[0.5, 0.0, -0.25], [0.0, 0.5, -0.25], [0.0, 0.0, 1.0]])
    return Camera(S @ raw.K, raw.R, raw.t, raw.width // 2, raw.height // 2)


def mosaic_meta(config: SimConfig) -> dict[str, Any]:
    """The ``mosaic`` entry of the thermal modality in ``scene.json``."""
    return {
        "layout": [list(row) for row in config.mosaic_layout],
        "demosaic": config.mosaic_demosaic,
        "raw_width": config.sensor.width,
        "raw_height": config.sensor.height,
    }


def raw_mosaic_frame(
    caster: MeshCaster, raw: Camera, config: SimConfig, rng: np.random.Generator | None
) -> tuple[np.ndarray, np.ndarray, ThermalView]:
    """One raw frame of the mosaic sensor, ``(H, W)`` float64 band radiance.

    Every sub-pixel casts its own ray through its own centre and sees the scene
    through its own micro-polarizer (and the polarizer's extinction ratio); noise
    is added per sub-pixel, σ = :func:`~tpmvs.simulate.thermal.noise_sigma`.

    Returns:
        The noisy frame, the noise-free frame, and the noise-free full-resolution
        view they were sampled from.
    """
    full = render_thermal_view(caster, raw, dataclasses.replace(config, netd_K=0.0), None)
    images = polarizer_images_from_stokes(
        full.stokes, output_angles_rad(config), extinction_ratio=config.extinction_ratio
    )
    clean = sample_mosaic(images, config.mosaic_layout)
    frame = clean
    if rng is not None and config.netd_K > 0:
        frame = clean + rng.normal(0.0, noise_sigma(config), clean.shape)
    return frame, clean, full


def render_mosaic_view(
    caster: MeshCaster, raw: Camera, config: SimConfig, rng: np.random.Generator | None = None
) -> ThermalView:
    """One view of the mosaic camera, demosaiced (``config.mosaic_demosaic``).

    Args:
        caster: ray caster of the object.
        raw: the camera of the raw focal-plane array (``config.sensor``).
        config: with ``thermal_mosaic`` set.
        rng: noise generator; None or ``netd_K == 0``: noise-free.

    Returns:
        A :class:`~tpmvs.simulate.thermal.ThermalView` on :func:`output_camera`'s
        pixels: ``images`` ``(h, w, 4)`` at :func:`output_angles_rad`, ``stokes``
        the Stokes of the demosaiced noise-free frame (what the camera measures
        without noise, IFOV error included), ``mask`` and ``normals`` of the rays
        through the output pixel centres.
    """
    frame, clean, full = raw_mosaic_frame(caster, raw, config, rng)
    lay, method, angles = config.mosaic_layout, config.mosaic_demosaic, output_angles_rad(config)
    images = demosaic(frame, lay, method).images
    stokes = stokes_from_polarizer_images(
        demosaic(clean, lay, method).images, angles, extinction_ratio=config.extinction_ratio
    )
    cam = output_camera(raw, config)
    centre = full  # bilinear: the raw pixels are the output pixels
    if cam is not raw:
        centre = render_thermal_view(caster, cam, dataclasses.replace(config, netd_K=0.0), None)
    return ThermalView(
        images=np.asarray(images, np.float32),
        stokes=np.asarray(stokes, np.float64),
        mask=centre.mask,
        normals=centre.normals,
    )
