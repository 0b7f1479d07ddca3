"""Mueller matrices of the paper (§3.1) and rotation of Stokes vectors.

Every surface matrix here is written in the **plane-of-incidence frame whose
first axis is the p direction** (the projection of the surface normal onto the
image plane), second axis the s direction; SPEC §1 and docs/conventions.md.
In this frame thermal emission has ``s1 > 0``. The paper's matrices are in the
s-first frame; they are the same matrices conjugated by ``diag(1, −1, 1, −1)``
(the sign of the ``s1`` coupling flips). ``s3`` follows Mitsuba 3 under that
map, so that ``reflection_mueller`` equals Mitsuba's ``specular_reflection``
conjugated by ``diag(1, −1, 1, −1)`` for complex η as well.

Matrices have shape ``(..., 4, 4)``; Stokes vectors are channels-last
``(..., 3)`` (linear) or ``(..., 4)``.
"""

from __future__ import annotations

from typing import Any

from tpmvs.errors import InputError
from tpmvs.physics._array import check_broadcast, check_finite, coerce, is_complex, namespace, stack
from tpmvs.physics.fresnel import fresnel_amplitudes


def _matrix(rows: list[list[Any]]) -> Any:
    return stack([stack(row, axis=-1) for row in rows], axis=-2)


def rotator(phi: Any) -> Any:
    """The paper's ``C(φ)``: re-expresses Stokes vectors of a frame whose first
    axis lies at angle ``φ`` (from +u towards +v) in the image frame.

    ``C(φ) = [[1,0,0,0],[0,cos2φ,−sin2φ,0],[0,sin2φ,cos2φ,0],[0,0,0,1]]``; the
    linear state at angle α in the rotated frame is at ``α + φ`` in the image.

    Args:
        phi: angles ``(...)`` in radians.

    Returns:
        ``(..., 4, 4)`` Mueller matrices.
    """
    (phi,) = coerce(phi)
    check_finite("phi", phi)
    xp = namespace(phi)
    c, s = xp.cos(2 * phi), xp.sin(2 * phi)
    one, zero = xp.ones_like(phi), xp.zeros_like(phi)
    return _matrix(
        [[one, zero, zero, zero], [zero, c, -s, zero], [zero, s, c, zero], [zero, zero, zero, one]]
    )


def rotate_stokes(s: Any, phi: Any) -> Any:
    """Apply :func:`rotator` to Stokes vectors without building the matrix.

    ``s1' = s1 cos2φ − s2 sin2φ``, ``s2' = s1 sin2φ + s2 cos2φ``; ``s0`` (and
    ``s3``) unchanged, so emission ``(s0, s1 > 0, 0)`` in the p-first frame of
    a normal with azimuth φ gets AoLP = φ.

    Args:
        s: Stokes vectors ``(..., 3)`` or ``(..., 4)``.
        phi: angles ``(...)`` in radians, broadcast against ``s[..., 0]``.

    Returns:
        Rotated Stokes vectors, same shape and kind as ``s``.
    """
    s, phi = coerce(s, phi)
    if s.ndim == 0 or s.shape[-1] not in (3, 4):
        raise InputError("s", f"last axis must be 3 or 4 Stokes components, got {tuple(s.shape)}")
    check_broadcast(s=s[..., 0], phi=phi)
    xp = namespace(s)
    c, si = xp.cos(2 * phi), xp.sin(2 * phi)
    s1 = s[..., 1] * c - s[..., 2] * si
    s2 = s[..., 1] * si + s[..., 2] * c
    return stack([s[..., 0], s1, s2, *([s[..., 3]] if s.shape[-1] == 4 else [])], axis=-1)


def _diattenuating(plus: Any, minus: Any, c: Any, d: Any) -> Any:
    zero = namespace(plus).zeros_like(plus)
    return _matrix(
        [
            [plus, minus, zero, zero],
            [minus, plus, zero, zero],
            [zero, zero, c, d],
            [zero, zero, -d, c],
        ]
    )


def _abs2(z: Any) -> Any:
    xp = namespace(z)
    return xp.real(z * xp.conj(z)) if is_complex(z) else z * z


def reflection_mueller(theta: Any, eta: Any) -> Any:
    """Specular reflection ``F^R(θ)`` (paper Eq. 5) in the p-first frame.

    ``[[R+, R−, 0, 0], [R−, R+, 0, 0], [0, 0, R× cosδ, R× sinδ],
    [0, 0, −R× sinδ, R× cosδ]]`` with ``R± = (R_p ± R_s)/2`` (p-first),
    ``R× cosδ = Re(r_p r_s*)`` and ``R× sinδ = −Im(r_p r_s*)``. For a real
    η > 1, cos δ = −1 below Brewster's angle and +1 above (the paper's rule),
    since ``r_s < 0`` and ``r_p`` changes sign there.

    Args:
        theta: angle of incidence ``(...)`` in radians, in [0, π/2].
        eta: relative refractive index ``(...)``, real > 0 or ``n + iκ``.

    Returns:
        ``(..., 4, 4)`` real Mueller matrices.
    """
    a = fresnel_amplitudes(theta, eta)
    xp = namespace(a.rs)
    Rs, Rp = _abs2(a.rs), _abs2(a.rp)
    x = a.rp * xp.conj(a.rs) if is_complex(a.rs) else a.rp * a.rs
    c = xp.real(x) if is_complex(x) else x
    d = -xp.imag(x) if is_complex(x) else xp.zeros_like(x)
    return _diattenuating(0.5 * (Rp + Rs), 0.5 * (Rp - Rs), c, d)


def transmission_mueller(theta: Any, eta: Any) -> Any:
    """Specular transmission ``F^T(θ)`` (paper Eq. 8) in the p-first frame.

    ``T± = (T_p ± T_s)/2``, ``T× = √(T_p T_s)``, δ = 0 (``t_s, t_p > 0``), with
    power transmittances ``T = 1 − R`` so that ``F^R + F^T`` conserves s0.

    Args:
        theta: angle of incidence ``(...)`` in radians.
        eta: real relative refractive index ``(...)`` > 0.

    Returns:
        ``(..., 4, 4)`` Mueller matrices (zero beyond the critical angle).
    """
    if is_complex(eta):
        raise InputError("eta", "transmission_mueller needs a real refractive index")
    a = fresnel_amplitudes(theta, eta)
    xp = namespace(a.rs)
    Ts, Tp = 1.0 - _abs2(a.rs), 1.0 - _abs2(a.rp)
    Ts, Tp = xp.clip(Ts, 0.0, 1.0), xp.clip(Tp, 0.0, 1.0)
    return _diattenuating(0.5 * (Tp + Ts), 0.5 * (Tp - Ts), xp.sqrt(Ts * Tp), xp.zeros_like(Ts))


def depolarizer(rho: Any) -> Any:
    """The paper's depolarizer ``D = diag(ρ, 0, 0, 0)`` ``(..., 4, 4)``.

    Args:
        rho: depolarized fraction (albedo) ``(...)``, in [0, 1].
    """
    (rho,) = coerce(rho)
    check_finite("rho", rho)
    zero = namespace(rho).zeros_like(rho)
    return _matrix([[rho, zero, zero, zero]] + [[zero] * 4] * 3)


def emission_mueller(theta: Any, eta: Any) -> Any:
    """Black-body emission ``𝓔(θ)`` (paper Eq. 14) in the p-first frame.

    Kirchhoff: ``ε_s = 1 − R_s``, ``ε_p = 1 − R_p``; the matrix maps the
    unpolarized black-body Stokes ``(B, 0, 0, 0)`` to ``(ε+ B, ε− B, 0, 0)`` with
    ``ε± = (ε_s + ε_p)/2, (ε_p − ε_s)/2`` (> 0: p-polarized emission).

    Args:
        theta: emission (zenith) angle ``(...)`` in radians.
        eta: relative refractive index ``(...)``, real > 0 or ``n + iκ``.

    Returns:
        ``(..., 4, 4)`` matrices whose only non-zero column is the first.
    """
    a = fresnel_amplitudes(theta, eta)
    eps_s, eps_p = 1.0 - _abs2(a.rs), 1.0 - _abs2(a.rp)
    zero = namespace(eps_s).zeros_like(eps_s)
    col = [0.5 * (eps_s + eps_p), 0.5 * (eps_p - eps_s), zero, zero]
    return _matrix([[c, zero, zero, zero] for c in col])
