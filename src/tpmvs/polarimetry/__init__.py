"""Polarimetry: images at polarizer angles → Stokes → AoLP/DoLP, demosaicing,
thermal masks and colour maps. NumPy in → NumPy out, torch in → torch out."""

from tpmvs.polarimetry.stokes import (
    aolp,
    distinct_angles_mod_pi,
    dolp,
    polarizer_images_from_stokes,
    polarizer_matrix,
    stokes_from_polarizer_images,
)

__all__ = [
    "aolp",
    "distinct_angles_mod_pi",
    "dolp",
    "polarizer_images_from_stokes",
    "polarizer_matrix",
    "stokes_from_polarizer_images",
]
