"""Polarimetry: images at polarizer angles → Stokes → AoLP/DoLP, demosaicing,
thermal masks and colour maps. NumPy in → NumPy out, torch in → torch out."""

from tpmvs.polarimetry.colormap import (
    aolp_dolp_key,
    aolp_dolp_to_rgb,
    aolp_to_rgb,
    dolp_scale,
    dolp_to_rgb,
    normals_to_rgb,
    save_png,
    shade_normals,
)
from tpmvs.polarimetry.legend import polarization_legend
from tpmvs.polarimetry.mask import thermal_mask
from tpmvs.polarimetry.mosaic import IMX250MZR_LAYOUT, Demosaiced, demosaic, mosaic
from tpmvs.polarimetry.stokes import (
    aolp,
    distinct_angles_mod_pi,
    dolp,
    polarizer_images_from_stokes,
    polarizer_matrix,
    stokes_from_polarizer_images,
)

__all__ = [
    "IMX250MZR_LAYOUT",
    "Demosaiced",
    "aolp",
    "aolp_dolp_key",
    "aolp_dolp_to_rgb",
    "aolp_to_rgb",
    "demosaic",
    "distinct_angles_mod_pi",
    "dolp",
    "dolp_scale",
    "dolp_to_rgb",
    "mosaic",
    "normals_to_rgb",
    "polarization_legend",
    "polarizer_images_from_stokes",
    "polarizer_matrix",
    "save_png",
    "shade_normals",
    "stokes_from_polarizer_images",
    "thermal_mask",
]
