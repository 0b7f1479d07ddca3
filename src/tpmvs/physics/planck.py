"""Black-body radiance: Planck's law and its integral over a sensor band.

Units: wavelengths in metres, temperatures in kelvin, spectral radiance in
W·m⁻²·sr⁻¹·m⁻¹, band radiance in W·m⁻²·sr⁻¹ (SPEC §1). The default band is the
8–14 µm LWIR window of a microbolometer.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from tpmvs.errors import InputError
from tpmvs.physics._array import check_broadcast, check_positive, coerce, namespace

H = 6.62607015e-34  # Planck constant, J·s (exact, SI 2019)
C = 299792458.0  # speed of light, m/s (exact)
K_B = 1.380649e-23  # Boltzmann constant, J/K (exact)
C1L = 2.0 * H * C**2  # first radiation constant for radiance, W·m²·sr⁻¹
C2 = H * C / K_B  # second radiation constant, m·K
LWIR_BAND = (8e-6, 14e-6)
A_X = 2.0 * K_B**4 / (H**3 * C**2)  # radiance per K⁴ per unit x-integral
_NODES = 96  # Gauss–Legendre nodes in x = c2/(λT); exact to ~1e-12 on LWIR bands


def planck_radiance(wavelength_m: Any, T_K: Any) -> Any:
    """Spectral radiance of a black body, ``B(λ, T) = 2hc²/λ⁵ / (exp(hc/λkT) − 1)``.

    Args:
        wavelength_m: wavelengths ``(...)`` in metres, > 0.
        T_K: temperatures ``(...)`` in kelvin, > 0 (broadcast with ``wavelength_m``).

    Returns:
        Spectral radiance ``(...)`` in W·m⁻²·sr⁻¹·m⁻¹ (per metre of wavelength).
    """
    lam, T = coerce(wavelength_m, T_K)
    check_broadcast(wavelength_m=lam, T_K=T)
    check_positive("wavelength_m", lam, " metres")
    check_positive("T_K", T, " kelvin")
    xp = namespace(lam)
    return C1L / lam**5 / xp.expm1(C2 / (lam * T))


@lru_cache(maxsize=4)
def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.polynomial.legendre.leggauss(n)


def _band_args(T_K: Any, lam1_m: float, lam2_m: float) -> tuple[Any, Any, Any]:
    (T,) = coerce(T_K)
    check_positive("T_K", T, " kelvin")
    if not (0 < lam1_m < lam2_m):
        raise InputError("lam1_m, lam2_m", f"need 0 < lam1_m < lam2_m, got {lam1_m}, {lam2_m}")
    # Planck in x = c2/(λT): B dλ = (2 k⁴ T⁴ / h³ c²) x³/(eˣ − 1) dx, smooth in x.
    # beyond x = 200 the integrand is below 1e-80: clipping keeps the nodes useful
    x_hi, x_lo = namespace(T).clip(C2 / (lam1_m * T), None, 200.0), C2 / (lam2_m * T)
    x_lo = namespace(T).clip(x_lo, None, 200.0)
    return T, x_lo, x_hi


def band_radiance(T_K: Any, lam1_m: float = LWIR_BAND[0], lam2_m: float = LWIR_BAND[1]) -> Any:
    """Black-body radiance integrated over the band ``[lam1_m, lam2_m]``.

    ``L(T) = ∫ B(λ, T) dλ``, computed by Gauss–Legendre quadrature in
    ``x = hc/(λkT)`` (relative error < 1e-10 on LWIR bands; differentiable).

    Args:
        T_K: temperatures ``(...)`` in kelvin, > 0.
        lam1_m: lower band edge in metres (default 8 µm).
        lam2_m: upper band edge in metres (default 14 µm).

    Returns:
        Band radiance ``(...)`` in W·m⁻²·sr⁻¹; about 54.93 at 300 K for 8–14 µm.
    """
    T, x_lo, x_hi = _band_args(T_K, lam1_m, lam2_m)
    xp = namespace(T)
    nodes, weights = coerce(*_gauss_legendre(_NODES), T)[:2]
    half, mid = 0.5 * (x_hi - x_lo), 0.5 * (x_hi + x_lo)
    x = mid[..., None] + half[..., None] * nodes
    integral = half * (weights * x**3 / xp.expm1(x)).sum(-1)
    return A_X * T**4 * integral


def band_radiance_dT(T_K: Any, lam1_m: float = LWIR_BAND[0], lam2_m: float = LWIR_BAND[1]) -> Any:
    """Temperature derivative ``dL/dT`` of :func:`band_radiance`, W·m⁻²·sr⁻¹·K⁻¹.

    Analytic (Leibniz rule on the x-integral):
    ``dL/dT = 4L/T − (a T³)(x₁⁴/(e^{x₁}−1) − x₂⁴/(e^{x₂}−1))`` with
    ``a = 2k⁴/(h³c²)``, ``x₁ = hc/(λ₁kT)``, ``x₂ = hc/(λ₂kT)``. Dividing a
    radiance difference by it converts to a temperature difference (NETD).

    Args:
        T_K: temperatures ``(...)`` in kelvin, > 0.
        lam1_m: lower band edge in metres.
        lam2_m: upper band edge in metres.

    Returns:
        ``(...)`` derivative, about 0.838 W·m⁻²·sr⁻¹·K⁻¹ at 300 K for 8–14 µm.
    """
    T, x_lo, x_hi = _band_args(T_K, lam1_m, lam2_m)
    xp = namespace(T)
    L = band_radiance(T, lam1_m, lam2_m)
    edge = x_hi**4 / xp.expm1(x_hi) - x_lo**4 / xp.expm1(x_lo)
    return 4.0 * L / T - A_X * T**3 * edge


def band_temperature(
    L: Any, lam1_m: float = LWIR_BAND[0], lam2_m: float = LWIR_BAND[1], iters: int = 40
) -> Any:
    """Inverse of :func:`band_radiance`: the black-body temperature of a band radiance.

    Newton's method on ``log L(T)`` in ``log T`` (``L`` is steep and convex in
    ``T``; in logs the iteration converges from a room-temperature start within
    a few steps for 1–10⁴ K), with :func:`band_radiance_dT` as the derivative.

    Args:
        L: band radiance ``(...)`` in W·m⁻²·sr⁻¹, > 0.
        lam1_m: lower band edge in metres.
        lam2_m: upper band edge in metres.
        iters: Newton iterations (stops early once every step is below 1e-13).

    Returns:
        ``(...)`` temperature in kelvin; NumPy in → NumPy out, torch in → torch out.
    """
    (L,) = coerce(L)
    check_positive("L", L, " W m^-2 sr^-1")
    xp = namespace(L)
    logL = xp.log(L)
    logT = xp.full_like(L, float(np.log(300.0)))
    for _ in range(iters):
        T = xp.exp(logT)
        Lt = band_radiance(T, lam1_m, lam2_m)
        slope = band_radiance_dT(T, lam1_m, lam2_m) * T / xp.clip(Lt, 1e-300, None)  # dlogL/dlogT
        step = (xp.log(xp.clip(Lt, 1e-300, None)) - logL) / slope
        step = xp.clip(step, -1.0, 1.0)
        logT = logT - step
        if float(abs(step).max()) < 1e-13:
            break
    return xp.exp(logT)
