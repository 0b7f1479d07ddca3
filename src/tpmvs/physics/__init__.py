"""Polarization physics: Planck, Fresnel, Mueller matrices, thermal emission.

Pure functions; NumPy arrays (or numbers) in → NumPy out, torch tensors in →
torch out (differentiable, on the input's device). Frames and signs are fixed
in docs/conventions.md: surface quantities live in the plane-of-incidence frame
whose first axis is the p direction; ``rotate_stokes(s, phi)`` takes them into
the image, where thermal emission then has AoLP = φ.
"""

from tpmvs.physics.emission import emission_dolp, emission_zenith_from_dolp, opaque_body_stokes
from tpmvs.physics.fresnel import (
    FresnelAmplitudes,
    brewster_angle,
    fresnel_amplitudes,
    fresnel_rp,
    fresnel_rs,
    fresnel_tp,
    fresnel_ts,
    snell,
)
from tpmvs.physics.mueller import (
    depolarizer,
    emission_mueller,
    reflection_mueller,
    rotate_stokes,
    rotator,
    transmission_mueller,
)
from tpmvs.physics.phase import opaque_body_stokes_incident, polarized_radiance, predicted_aolp
from tpmvs.physics.planck import (
    LWIR_BAND,
    band_radiance,
    band_radiance_dT,
    band_temperature,
    planck_radiance,
)

__all__ = [
    "LWIR_BAND",
    "FresnelAmplitudes",
    "band_radiance",
    "band_radiance_dT",
    "band_temperature",
    "brewster_angle",
    "depolarizer",
    "emission_dolp",
    "emission_mueller",
    "emission_zenith_from_dolp",
    "fresnel_amplitudes",
    "fresnel_rp",
    "fresnel_rs",
    "fresnel_tp",
    "fresnel_ts",
    "opaque_body_stokes",
    "opaque_body_stokes_incident",
    "planck_radiance",
    "polarized_radiance",
    "predicted_aolp",
    "reflection_mueller",
    "rotate_stokes",
    "rotator",
    "snell",
    "transmission_mueller",
]
