"""Polarized thermal emission of an opaque body, and its DoLP–zenith relation.

An opaque surface (no transmission in the LWIR) at temperature T emits
``ε_s B/2`` and ``ε_p B/2`` in its s and p polarizations (Kirchhoff:
``ε = 1 − R``) and reflects a uniform, unpolarized environment at ``T_env``.
In the p-first plane-of-incidence frame (docs/conventions.md) the sum is

    s0 = ε+ B(T) + R+ B(T_env),   s1 = (ε_p − ε_s)/2 · (B(T) − B(T_env)),   s2 = 0,

so DoLP shrinks as T → T_env and ``s1`` changes sign (AoLP turns by 90°) when
the object is colder than its surroundings.
"""

from __future__ import annotations

from typing import Any

from tpmvs.errors import InputError
from tpmvs.physics._array import (
    check_broadcast,
    check_eta,
    check_finite,
    coerce,
    is_complex,
    namespace,
)
from tpmvs.physics.planck import LWIR_BAND, band_radiance


def _real_eta(theta: Any, eta: Any, fn: str) -> tuple[Any, Any]:
    if is_complex(eta):
        raise InputError("eta", f"{fn} has a closed form for real η only")
    theta, eta = coerce(theta, eta)
    check_broadcast(theta=theta, eta=eta)
    check_finite("theta", theta)
    check_eta(eta)
    return theta, eta


def emission_dolp(theta: Any, eta: Any) -> Any:
    """DoLP of thermal emission at zenith angle θ (the paper's Eq. 17).

    ``(η − 1/η)² sin²θ / (2 + 2η² − (η + 1/η)² sin²θ + 4 cosθ √(η² − sin²θ))``,
    which equals ``(ε_p − ε_s)/(ε_p + ε_s)`` from Kirchhoff. The paper prints
    ``(η + 1/η)`` unsquared in the denominator: a typo (it breaks that identity).
    η = 1.5 gives 0.0170 at 30° and 0.0959 at 60°; the maximum, at 90°, is
    ``(η² − 1)/(η² + 1)``.

    Args:
        theta: zenith angle ``(...)`` in radians, in [0, π/2].
        eta: real relative refractive index ``(...)`` > 0.

    Returns:
        ``(...)`` degree of linear polarization in [0, 1).
    """
    theta, eta = _real_eta(theta, eta, "emission_dolp")
    xp = namespace(theta)
    s2 = xp.sin(theta) ** 2
    num = (eta - 1 / eta) ** 2 * s2
    den = 2 + 2 * eta**2 - (eta + 1 / eta) ** 2 * s2 + 4 * xp.cos(theta) * xp.sqrt(eta**2 - s2)
    return num / den


def emission_zenith_from_dolp(dolp: Any, eta: Any) -> Any:
    """Inverse of :func:`emission_dolp` in θ, in closed form.

    ``dolp`` is the DoLP of the emission alone. A thermal image's DoLP also holds the
    reflected room, which lowers it; take the room out first
    (:func:`tpmvs.recon.polsweep.emission_dolp`: ``|s12| / |s0 − B_env|``). Fed the
    raw DoLP of an object at 45 °C in a 23 °C room, this returns a zenith 16–20°
    too low (``benchmarks/bench_polsweep.py --per-pixel``).

    With ``x = sin²θ``, ``a = (η + 1/η)²``, ``b = (η − 1/η)²``, squaring Eq. 17
    gives ``A x² + B x + C = 0`` with ``A = (b + ρa)² − 16ρ²``,
    ``B = 4ρ(1 + η²)(4ρ − b − ρa)``, ``C = 4ρ²(η² − 1)²``; of its two roots the
    one that satisfies the unsquared equation is kept.

    Args:
        dolp: measured DoLP ``(...)``; clipped to ``[0, (η² − 1)/(η² + 1)]``.
        eta: real relative refractive index ``(...)`` > 1.

    Returns:
        ``(...)`` zenith angle in radians, in [0, π/2].
    """
    rho, eta = _real_eta(dolp, eta, "emission_zenith_from_dolp")
    if bool((eta <= 1).any()):
        raise InputError("eta", "must be > 1 to invert the emission DoLP")
    xp = namespace(rho)
    rho = xp.clip(rho, 0.0, None)
    rho = xp.where(rho > (eta**2 - 1) / (eta**2 + 1), (eta**2 - 1) / (eta**2 + 1), rho)
    a, b, e2 = (eta + 1 / eta) ** 2, (eta - 1 / eta) ** 2, eta**2
    A = (b + rho * a) ** 2 - 16 * rho**2
    B = 4 * rho * (1 + e2) * (4 * rho - b - rho * a)
    C = 4 * rho**2 * (e2 - 1) ** 2
    root = xp.sqrt(xp.clip(B * B - 4 * A * C, 0.0, None))
    candidates = [(-B + root) / (2 * A), (-B - root) / (2 * A)]
    thetas = [xp.arcsin(xp.sqrt(xp.clip(x, 0.0, 1.0))) for x in candidates]
    errors = [xp.abs(emission_dolp(t, eta) - rho) for t in thetas]
    return xp.where(errors[0] <= errors[1], thetas[0], thetas[1])


def opaque_body_stokes(
    theta: Any,
    eta: Any,
    T_K: Any,
    T_env_K: Any,
    band: tuple[float, float] = LWIR_BAND,
) -> Any:
    """Linear Stokes of an opaque body under a uniform unpolarized environment.

    Emission (``𝓔(θ)`` applied to black-body radiance at ``T_K``) plus specular
    reflection (``F^R(θ)``) of black-body radiance at ``T_env_K``; see the
    module docstring for the closed form. Frame: plane of incidence, **first
    axis = p direction** (emission has s1 > 0); bring it into the image with
    ``rotate_stokes(s, phi)`` to get AoLP = φ.

    Args:
        theta: zenith angle ``(...)`` in radians, in [0, π/2].
        eta: relative refractive index ``(...)``, real > 0 or ``n + iκ``.
        T_K: object temperature ``(...)`` in kelvin, > 0.
        T_env_K: environment temperature ``(...)`` in kelvin, > 0.
        band: sensor band ``(λ₁, λ₂)`` in metres.

    Returns:
        ``(..., 3)`` Stokes ``(s0, s1, s2)`` in W·m⁻²·sr⁻¹.
    """
    from tpmvs.physics.phase import opaque_body_stokes_incident

    check_broadcast(theta=theta, eta=eta, T_K=T_K, T_env_K=T_env_K)
    return opaque_body_stokes_incident(theta, eta, T_K, band_radiance(T_env_K, *band), band)
