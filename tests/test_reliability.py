"""AoLP reliability against Monte-Carlo simulations of noisy polarizer images."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from tpmvs.errors import InputError
from tpmvs.recon.reliability import (
    aolp_reliability,
    aolp_resultant,
    aolp_std,
    estimate_image_noise,
    stokes_noise_std,
)

ANGLES4 = np.deg2rad([0.0, 45.0, 90.0, 135.0])


def _noisy_images(s0, dolp, phi, sigma_i, n, angles=ANGLES4, seed=0):
    """``(n, A)`` images of one Stokes vector behind ideal polarizers, plus noise."""
    rng = np.random.default_rng(seed)
    s1, s2 = s0 * dolp * np.cos(2 * phi), s0 * dolp * np.sin(2 * phi)
    clean = 0.5 * (s0 + s1 * np.cos(2 * angles) + s2 * np.sin(2 * angles))
    return clean + sigma_i * rng.standard_normal((n, len(angles)))


def _lstsq_stokes(images, angles=ANGLES4):
    A = 0.5 * np.stack([np.ones_like(angles), np.cos(2 * angles), np.sin(2 * angles)], -1)
    return images @ np.linalg.pinv(A).T


@pytest.mark.parametrize("rho", [0.05, 0.3, 1.0, 2.0, 5.0, 30.0])
def test_resultant_matches_monte_carlo(rho):
    """R(ρ) = E[cos 2(φ̂ − φ)] for the full pipeline images -> Stokes -> AoLP."""
    sigma_i, s0, phi, n = 0.01, 1.0, 0.7, 200_000
    sigma_s = stokes_noise_std(sigma_i, ANGLES4)[1]
    dolp = rho * sigma_s / s0
    st = _lstsq_stokes(_noisy_images(s0, dolp, phi, sigma_i, n))
    aolp = 0.5 * np.arctan2(st[:, 2], st[:, 1])
    mc = np.cos(2 * (aolp - phi)).mean()
    se = np.cos(2 * (aolp - phi)).std() / math.sqrt(n)
    assert abs(float(aolp_resultant(torch.tensor(rho, dtype=torch.float64))) - mc) < 4 * se + 1e-4


def test_small_noise_aolp_std_matches_monte_carlo():
    sigma_i, s0, dolp, phi, n = 0.002, 1.0, 0.05, 2.0, 100_000
    sigma_s = stokes_noise_std(sigma_i, ANGLES4)[1]
    st = _lstsq_stokes(_noisy_images(s0, dolp, phi, sigma_i, n, seed=3))
    err = np.angle(np.exp(1j * (np.arctan2(st[:, 2], st[:, 1]) - 2 * phi))) / 2
    predicted = float(aolp_std(torch.tensor(s0), torch.tensor(dolp), sigma_s))
    assert abs(err.std() / predicted - 1) < 0.02


@pytest.mark.parametrize("deg", [(0, 45, 90, 135), (0, 60, 120), (10, 50, 95, 130, 170)])
def test_stokes_noise_std_matches_monte_carlo(deg):
    angles = np.deg2rad(deg)
    st = _lstsq_stokes(_noisy_images(1.0, 0.1, 0.3, 0.05, 100_000, angles, seed=1), angles)
    sd0, sd12 = stokes_noise_std(0.05, angles)
    assert abs(st[:, 0].std() / sd0 - 1) < 0.02
    assert abs(math.sqrt(0.5 * (st[:, 1].var() + st[:, 2].var())) / sd12 - 1) < 0.02
    if len(deg) == 4:  # closed form for the standard four angles
        assert math.isclose(sd0, 0.05) and math.isclose(sd12, math.sqrt(2) * 0.05)


def test_estimate_image_noise_recovers_sigma():
    rng = np.random.default_rng(5)
    s0, dolp, phi = rng.uniform(1, 2, (64, 64, 1)), rng.uniform(0, 0.3, (64, 64, 1)), 1.1
    clean = 0.5 * s0 * (1 + dolp * np.cos(2 * (ANGLES4 - phi)))
    images = clean + 0.03 * rng.standard_normal((64, 64, 4))
    mask = np.zeros((64, 64), bool)
    mask[8:56, 8:56] = True
    assert abs(estimate_image_noise(images, ANGLES4, mask) / 0.03 - 1) < 0.03
    with pytest.raises(InputError, match="angles_rad"):
        estimate_image_noise(images[..., :3], ANGLES4[:3])
    with pytest.raises(InputError, match="mask"):
        estimate_image_noise(images, ANGLES4, np.zeros((64, 64), bool))


def test_reliability_modes_and_limits():
    sigma = 0.01
    m = torch.tensor([0.0, 1e-4, 0.01, 0.05, 1.0], dtype=torch.float64)
    st = torch.stack([torch.ones_like(m), m * math.cos(0.4), m * math.sin(0.4)], -1)
    w = aolp_reliability(st, sigma, debias=False)
    torch.testing.assert_close(w, aolp_resultant(m / sigma))
    assert w[0] == 0 and w[-1] > 0.999 and torch.all(w.diff() > 0)
    # inverse variance: weight ½ where the small-noise AoLP std equals std0
    m_half = sigma / (2 * math.radians(10))
    st_half = torch.tensor([[1.0, m_half, 0.0]], dtype=torch.float64)
    w_half = aolp_reliability(st_half, sigma, mode="inverse_variance", debias=False)
    torch.testing.assert_close(w_half, torch.tensor([0.5], dtype=torch.float64))
    # debiasing: pure noise (E|s12|² = 2σ²) gets weight near 0
    rng = np.random.default_rng(2)
    noise = torch.as_tensor(np.c_[np.ones(10000), sigma * rng.standard_normal((10000, 2))])
    raw = aolp_reliability(noise, sigma, debias=False).mean()
    assert aolp_reliability(noise, sigma).mean() < 0.5 * raw


def test_reliability_bad_inputs():
    st = torch.ones(4, 3)
    with pytest.raises(InputError, match="mode"):
        aolp_reliability(st, 0.1, mode="magic")
    with pytest.raises(InputError, match="sigma_s"):
        aolp_reliability(st, 0.0)
    with pytest.raises(InputError, match="stokes"):
        aolp_reliability(torch.ones(4, 2), 0.1)
    with pytest.raises(InputError, match="angles_rad"):
        stokes_noise_std(0.1, [0.0, math.pi])
