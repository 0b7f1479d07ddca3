"""The phase of thermal polarization: emission against reflection (docs/conventions.md §16).

An opaque body (η real or complex; Kirchhoff ``ε = 1 − R`` per polarization) at
temperature T that reflects an unpolarized incident radiance ``L_in`` along its mirror
direction sends, in the p-first plane-of-incidence frame,

    s0 = ε+ B(T) + R+ L_in,    s1 = (ε_p − ε_s)/2 · (B(T) − L_in),    s2 = 0,

with ``ε+ = 1 − R+ = 1 − (R_s + R_p)/2`` and ``ε_p − ε_s = R_s − R_p ≥ 0``. The sign of
s1 is the sign of ``B(T) − L_in``: where the object outshines what it reflects the
light is p-polarized (AoLP = φ), where the reflection wins it is s-polarized
(AoLP = φ + π/2), and at ``B(T) = L_in`` the linear polarization vanishes whatever
the angle. ``L_in`` is ``B(T_env)`` for a uniform room; a hot neighbour, a lamp or the
operator seen along the mirror ray raise it locally.
"""

from __future__ import annotations

from typing import Any

from tpmvs.errors import InputError
from tpmvs.physics._array import check_broadcast, check_finite, coerce, namespace, stack
from tpmvs.physics.fresnel import fresnel_rp, fresnel_rs
from tpmvs.physics.planck import LWIR_BAND, band_radiance


def opaque_body_stokes_incident(
    theta: Any,
    eta: Any,
    T_K: Any,
    L_incident: Any,
    band: tuple[float, float] = LWIR_BAND,
) -> Any:
    """Linear Stokes of an opaque body at ``T_K`` reflecting an unpolarized radiance.

    The same model as :func:`tpmvs.physics.opaque_body_stokes`, with the environment
    given as the band radiance ``L_incident`` arriving along the mirror ray instead of
    a temperature (so that ``L_incident = band_radiance(T_env_K)`` gives the same
    result). Frame: plane of incidence, first axis = p.

    Args:
        theta: zenith angle ``(...)`` in radians, in [0, π/2].
        eta: relative refractive index ``(...)``, real > 0 or ``n + iκ``.
        T_K: object temperature ``(...)`` in kelvin, > 0.
        L_incident: band radiance ``(...)`` in W·m⁻²·sr⁻¹ arriving along the mirror
            direction (unpolarized), ≥ 0.
        band: sensor band ``(λ₁, λ₂)`` in metres.

    Returns:
        ``(..., 3)`` Stokes ``(s0, s1, s2)`` in W·m⁻²·sr⁻¹.
    """
    check_broadcast(theta=theta, eta=eta, T_K=T_K, L_incident=L_incident)
    theta, T_K, L_in = coerce(theta, T_K, L_incident)
    check_finite("L_incident", L_in)
    if bool((L_in < 0).any()):
        raise InputError("L_incident", "must be a radiance >= 0 W m^-2 sr^-1")
    Rs, Rp = fresnel_rs(theta, eta), fresnel_rp(theta, eta)
    L = band_radiance(T_K, *band)
    r_plus = 0.5 * (Rs + Rp)
    s0 = (1.0 - r_plus) * L + r_plus * L_in
    s1 = 0.5 * (Rs - Rp) * (L - L_in)
    return stack([s0, s1, namespace(s0).zeros_like(s0 * s1)], axis=-1)


def polarized_radiance(
    theta: Any,
    eta: Any,
    T_K: Any,
    L_incident: Any,
    band: tuple[float, float] = LWIR_BAND,
) -> Any:
    """Signed linear polarization ``s1 = (ε_p − ε_s)/2 · (B(T) − L_in)`` (p-first frame).

    Positive: emission-dominated, AoLP = φ; negative: reflection-dominated,
    AoLP = φ + π/2; its magnitude is the polarized radiance ``DoLP · s0``. Arguments
    as :func:`opaque_body_stokes_incident`.

    Returns:
        ``(...)`` W·m⁻²·sr⁻¹.
    """
    return opaque_body_stokes_incident(theta, eta, T_K, L_incident, band)[..., 1]


def predicted_aolp(
    phi: Any,
    theta: Any,
    eta: Any,
    T_K: Any,
    L_incident: Any,
    band: tuple[float, float] = LWIR_BAND,
) -> Any:
    """AoLP in [0, π) that the phase rule predicts: φ where the body outshines what it
    reflects (``B(T) > L_in``), φ + π/2 where it does not.

    Args:
        phi: normal azimuth ``(...)`` in the image, radians (SPEC §1).
        theta, eta, T_K, L_incident, band: as :func:`opaque_body_stokes_incident`.

    Returns:
        ``(...)`` radians; undefined (φ + π/2) where the polarization is exactly zero.
    """
    s1 = polarized_radiance(theta, eta, T_K, L_incident, band)
    phi, s1 = coerce(phi, s1)
    xp = namespace(s1)
    return xp.remainder(phi + xp.where(s1 > 0, 0.0, 0.5 * xp.pi), xp.pi)
