"""Snell's law and Fresnel coefficients at a smooth interface.

Conventions (docs/conventions.md §Fresnel):

- ``theta`` is the angle of incidence (= the zenith angle θ of SPEC §1) in
  radians, ``eta`` the relative refractive index n_object / n_outside, real or
  complex ``n + iκ`` (κ ≥ 0 absorbs).
- Amplitudes use the Hecht sign convention (``r_p = −r_s`` at normal
  incidence): ``r_s = (cosθ − k)/(cosθ + k)`` and
  ``r_p = (η² cosθ − k)/(η² cosθ + k)`` with ``k = η cosθ_t = √(η² − sin²θ)``.
  For a dielectric with η > 1, ``r_s < 0`` everywhere and ``r_p > 0`` below
  Brewster's angle ``atan η``, so ``r_s r_p < 0`` there: the paper's cos δ = −1.
- Intensity coefficients are energy fractions: ``R = |r|²`` and ``T = 1 − R``
  (for real η this equals ``(k/cosθ)|t|²``; for absorbing η it is the
  absorbed fraction, which is what Kirchhoff's law needs).

The paper writes ``T_s = t_s²`` without the factor ``k/cosθ``; that is the
squared amplitude, not the transmitted power, and breaks ``R + T = 1``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from tpmvs.physics._array import (
    check_broadcast,
    check_eta,
    check_finite,
    coerce,
    is_complex,
    is_torch,
    namespace,
)


class FresnelAmplitudes(NamedTuple):
    """Fresnel amplitude coefficients ``(...)``; complex where η is complex or
    the wave is totally internally reflected (η < 1 beyond the critical angle)."""

    rs: Any
    rp: Any
    ts: Any
    tp: Any


def _prepare(theta: Any, eta: Any) -> tuple[Any, Any, Any, Any]:
    theta, eta = coerce(theta, eta)
    check_broadcast(theta=theta, eta=eta)
    check_finite("theta", theta)
    check_eta(eta)
    xp = namespace(theta)
    cos, sin2 = xp.cos(theta), xp.sin(theta) ** 2
    radicand = eta**2 - sin2
    if not is_complex(radicand) and bool((radicand < 0).any()):
        # total internal reflection: the transmitted wave is evanescent
        radicand = radicand.to(_complex_of(radicand)) if is_torch(radicand) else radicand + 0j
    return xp, cos, eta, xp.sqrt(radicand)


def _complex_of(x: Any) -> Any:
    import torch

    return torch.complex64 if x.dtype == torch.float32 else torch.complex128


def snell(theta: Any, eta: Any) -> Any:
    """Refraction angle ``θ_t = asin(sin θ / η)`` in radians.

    Args:
        theta: angle of incidence ``(...)`` in radians.
        eta: relative refractive index ``(...)``, real > 0 (complex gives the
            complex angle).

    Returns:
        ``(...)`` refraction angle; for real η < 1 beyond the critical angle
        the argument is clipped, giving π/2 (total internal reflection).
    """
    theta, eta = coerce(theta, eta)
    check_broadcast(theta=theta, eta=eta)
    check_finite("theta", theta)
    check_eta(eta)
    xp = namespace(theta)
    ratio = xp.sin(theta) / eta
    if not is_complex(ratio):
        ratio = xp.clip(ratio, -1.0, 1.0)
    return xp.arcsin(ratio)


def fresnel_amplitudes(theta: Any, eta: Any) -> FresnelAmplitudes:
    """Amplitude coefficients ``r_s, r_p, t_s, t_p`` (Hecht signs, see module).

    Args:
        theta: angle of incidence ``(...)`` in radians, in [0, π/2].
        eta: relative refractive index ``(...)``, real > 0 or ``n + iκ``.

    Returns:
        :class:`FresnelAmplitudes` of arrays broadcast from the inputs.
    """
    _, cos, eta, k = _prepare(theta, eta)
    e2c = eta**2 * cos
    return FresnelAmplitudes(
        rs=(cos - k) / (cos + k),
        rp=(e2c - k) / (e2c + k),
        ts=2 * cos / (cos + k),
        tp=2 * eta * cos / (e2c + k),
    )


def _abs2(z: Any) -> Any:
    xp = namespace(z)
    return xp.real(z * xp.conj(z)) if is_complex(z) else z * z


def fresnel_rs(theta: Any, eta: Any) -> Any:
    """s-polarized reflectance ``R_s = |r_s|²`` ``(...)``, in [0, 1]."""
    return _abs2(fresnel_amplitudes(theta, eta).rs)


def fresnel_rp(theta: Any, eta: Any) -> Any:
    """p-polarized reflectance ``R_p = |r_p|²`` ``(...)``, zero at Brewster's angle."""
    return _abs2(fresnel_amplitudes(theta, eta).rp)


def fresnel_ts(theta: Any, eta: Any) -> Any:
    """s-polarized transmittance (power fraction) ``T_s = 1 − R_s`` ``(...)``."""
    return 1.0 - fresnel_rs(theta, eta)


def fresnel_tp(theta: Any, eta: Any) -> Any:
    """p-polarized transmittance (power fraction) ``T_p = 1 − R_p`` ``(...)``."""
    return 1.0 - fresnel_rp(theta, eta)


def brewster_angle(eta: Any) -> Any:
    """Brewster's angle ``atan η`` in radians for a real η > 0 ``(...)``."""
    (eta,) = coerce(eta)
    check_eta(eta)
    return namespace(eta).arctan(eta)
