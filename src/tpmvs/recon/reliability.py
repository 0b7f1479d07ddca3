"""How much to trust each pixel's AoLP, from its DoLP and the image noise.

Thermal emission is weakly polarized (η = 1.5: DoLP 0.0017 at 10° zenith), so
near the centre of an object the measured ``(s1, s2)`` is mostly noise and its
angle, twice the AoLP, is nearly uniform. Model: ``(s1, s2) = m (cos 2φ, sin 2φ)
+ n`` with ``m = s0 · DoLP`` and ``n ~ N(0, σ_s² I₂)``. Then with ``ρ = m / σ_s``
and ``k = ρ² / 4`` the mean resultant length of the doubled AoLP error is exact:

    R(ρ) = E[cos 2(φ̂ − φ)] = √π/2 · ρ/√2 · e^{−k} (I₀(k) + I₁(k))

(the angle of a Gaussian vector with offset; R → 1 − 1/(2ρ²) for large ρ,
R ≈ √(π/8) ρ for small ρ). At a surface point whose true normal projects onto
the image with length ``sin θ`` the expected TSC residual is
``sin²θ (1 − R) / 2``: ``R`` is the share of the TSC term that is signal, and is
the default weight. ``"inverse_variance"`` uses the small-noise AoLP standard
deviation ``σ_s / (2 m)`` instead: ``w = 1 / (1 + var / var0)``.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from tpmvs.errors import InputError

MODES = ("resultant", "inverse_variance")


def stokes_noise_std(image_noise_std: float, angles_rad) -> tuple[float, float]:
    """Noise standard deviations of ``s0`` and of ``s1``/``s2`` (their RMS) for the
    least-squares Stokes fit of images with i.i.d. noise ``image_noise_std`` behind
    ideal polarizers at ``angles_rad`` (SPEC §1: ``I = ½ (s0 + s1 cos2α + s2 sin2α)``).

    For 0/45/90/135° this gives ``σ_s0 = σ_I`` and ``σ_s1 = σ_s2 = √2 σ_I``.
    """
    A = _design(angles_rad)
    cov = np.linalg.inv(A.T @ A) * float(image_noise_std) ** 2
    return math.sqrt(cov[0, 0]), math.sqrt(0.5 * (cov[1, 1] + cov[2, 2]))


def estimate_image_noise(images, angles_rad, mask=None, robust: bool = False) -> float:
    """Estimate the per-image noise std from the misfit of the Stokes model.

    Args:
        images: ``(..., A)`` intensities at ``A ≥ 4`` polarizer angles (channels-last).
        angles_rad: ``(A,)`` polarizer angles, radians.
        mask: optional bool array of the leading shape; pixels used for the estimate.
        robust: use the median of the per-pixel residual energy instead of its mean
            (scaled by the median of χ² with ``A − 3`` degrees of freedom), so that a
            minority of pixels with a misfit that is not noise (edges) is ignored.

    Returns:
        ``σ_I``: ``sqrt(mean residual² · A / (A − 3))`` over the chosen pixels, an
        unbiased variance estimate for Gaussian noise (the fit has 3 unknowns).
    """
    A = _design(angles_rad)
    n_a = A.shape[0]
    if n_a < 4:
        raise InputError("angles_rad", "need at least 4 angles to estimate noise from the fit")
    I = np.asarray(images, dtype=np.float64)
    if I.shape[-1] != n_a:
        raise InputError("images", f"last axis has {I.shape[-1]} angles, expected {n_a}")
    if mask is not None:
        I = I[np.asarray(mask, dtype=bool)]
    I = I.reshape(-1, n_a)
    if len(I) == 0:
        raise InputError("mask", "selects no pixel")
    P = np.eye(n_a) - A @ np.linalg.pinv(A)  # projector onto the residual space
    r = I @ P.T
    energy = (r**2).sum(-1)  # σ² χ²(A − 3) per pixel for Gaussian noise
    if robust:
        from scipy.stats import chi2

        return math.sqrt(float(np.median(energy)) / float(chi2.ppf(0.5, n_a - 3)))
    return math.sqrt(energy.mean() / (n_a - 3))


def aolp_resultant(rho: torch.Tensor) -> torch.Tensor:
    """Mean resultant length ``R(ρ) = E[cos 2(φ̂ − φ)]`` (module docstring), ``ρ ≥ 0``."""
    rho = torch.as_tensor(rho).clamp_min(0)
    k = rho**2 / 4
    return (
        math.sqrt(math.pi) / 2 * rho / math.sqrt(2) * (torch.special.i0e(k) + torch.special.i1e(k))
    ).clamp(0, 1)


def aolp_std(s0: torch.Tensor, dolp: torch.Tensor, sigma_s: float) -> torch.Tensor:
    """Small-noise AoLP standard deviation ``σ_s / (2 s0 DoLP)`` in radians (``inf``
    where ``s0 · DoLP = 0``)."""
    return sigma_s / (2 * s0 * dolp)


def aolp_reliability(
    stokes: torch.Tensor,
    sigma_s: float,
    mode: str = "resultant",
    std0_rad: float = math.radians(10.0),
    debias: bool = True,
) -> torch.Tensor:
    """Per-pixel weight in [0, 1] of a TSC term, from the measured Stokes vector.

    Args:
        stokes: ``(..., 3)`` measured ``(s0, s1, s2)``.
        sigma_s: noise std of ``s1`` and ``s2`` (see :func:`stokes_noise_std`), same
            units as ``stokes``; must be > 0.
        mode: ``"resultant"`` (``R(ρ)``) or ``"inverse_variance"``
            (``1 / (1 + (σ_φ / std0_rad)²)``).
        std0_rad: AoLP std at which ``"inverse_variance"`` gives weight ½.
        debias: estimate ``m`` as ``sqrt(max(|s12|² − 2σ_s², 0))`` (the measured
            magnitude is biased upwards by the noise, ``E|s12|² = m² + 2σ_s²``).

    Returns:
        ``(...,)`` weights, 0 where there is no polarization signal.
    """
    if mode not in MODES:
        raise InputError("mode", f"must be one of {MODES}, got {mode!r}")
    if not sigma_s > 0:
        raise InputError("sigma_s", f"must be positive, got {sigma_s}")
    stokes = torch.as_tensor(stokes)
    if stokes.shape[-1] != 3:
        raise InputError("stokes", f"last axis must hold (s0, s1, s2), got {tuple(stokes.shape)}")
    m2 = stokes[..., 1] ** 2 + stokes[..., 2] ** 2
    if debias:
        m2 = (m2 - 2 * sigma_s**2).clamp_min(0)
    rho = m2.sqrt() / sigma_s
    if mode == "resultant":
        return aolp_resultant(rho)
    var = 1 / (4 * rho**2).clamp_min(1e-30)  # (σ_s / 2m)²
    return 1 / (1 + var / std0_rad**2)


def ifov_factor(stokes: torch.Tensor, scale: float) -> torch.Tensor:
    """Share of a mosaic pixel's TSC weight its AoLP keeps, given how much the
    radiance changes around it.

    The four samples of a super-pixel see four points of the scene, so where s0
    changes across the block the demosaiced ``(s1, s2)`` holds a false part that is
    not noise and does not average out: at first order the gradient of s0 times the
    samples' offsets (which ``demosaic(..., "centred")`` cancels), beyond it the
    steps at contours. Its size follows ``D``, the range of s0 over the pixel's
    3×3 neighbourhood; what matters is ``q = D / |s12|``. The factor is
    ``1 / (1 + q / scale)``: a pixel whose s0 changes by ``scale`` times its polarized
    magnitude keeps half its weight. On the suite's mosaic scenes (centred) the mean
    resultant length of the AoLP error, binned by ``q``, falls that way with ``scale``
    20–30 on spot (0.96 at q ≈ 1.3, 0.64 at q ≈ 13, 0.49 at q ≈ 26) and about 16 on
    grooved; trained on, the two preferred 10 (``TrainConfig.mosaic_ifov``,
    ``benchmarks/results/mosaic.md``).

    Args:
        stokes: ``(..., H, W, 3)`` measured Stokes images.
        scale: ``q`` at which the factor is ½; must be > 0.

    Returns:
        ``(..., H, W)`` factors in (0, 1]; 1 where s0 is flat.
    """
    if not scale > 0:
        raise InputError("scale", f"must be positive, got {scale}")
    stokes = torch.as_tensor(stokes)
    if stokes.ndim < 3 or stokes.shape[-1] != 3:
        raise InputError("stokes", f"must be (..., H, W, 3), got {tuple(stokes.shape)}")
    s0 = stokes[..., 0]
    lead = s0.shape[:-2]
    x = s0.reshape(-1, 1, *s0.shape[-2:])
    hi = torch.nn.functional.max_pool2d(x, 3, stride=1, padding=1)
    lo = -torch.nn.functional.max_pool2d(-x, 3, stride=1, padding=1)
    D = (hi - lo).reshape(*lead, *s0.shape[-2:])
    m = torch.hypot(stokes[..., 1], stokes[..., 2])
    return 1.0 / (1.0 + D / (scale * m.clamp_min(1e-30)))


def _design(angles_rad) -> np.ndarray:
    a = np.asarray(angles_rad, dtype=np.float64).reshape(-1)
    if len(a) < 3 or not np.all(np.isfinite(a)):
        raise InputError("angles_rad", "need at least 3 finite polarizer angles")
    A = 0.5 * np.stack([np.ones_like(a), np.cos(2 * a), np.sin(2 * a)], axis=-1)
    if np.linalg.matrix_rank(A) < 3:
        raise InputError("angles_rad", "fewer than 3 distinct angles mod π: Stokes undetermined")
    return A
