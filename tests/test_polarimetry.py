"""Stokes recovery, AoLP/DoLP: exact on synthetic data, polanalyser as an oracle."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from tpmvs.errors import InputError
from tpmvs.polarimetry import (
    aolp,
    distinct_angles_mod_pi,
    dolp,
    polarizer_images_from_stokes,
    stokes_from_polarizer_images,
)

RNG = np.random.default_rng(5)
QUAD = np.deg2rad([0, 45, 90, 135])


def _random_stokes(shape):
    s = RNG.normal(size=(*shape, 3))
    s[..., 0] = np.hypot(s[..., 1], s[..., 2]) + RNG.uniform(0.1, 2, shape)
    return s


@pytest.mark.parametrize("n", [3, 4, 5, 8])
@pytest.mark.parametrize("ratio", [None, 30.0])
def test_exact_recovery_at_any_angles(n, ratio):
    s = _random_stokes((6, 5))
    angles = RNG.uniform(-2 * np.pi, 2 * np.pi, n)
    images = polarizer_images_from_stokes(s, angles, extinction_ratio=ratio)
    np.testing.assert_allclose(stokes_from_polarizer_images(images, angles, ratio), s, atol=1e-10)


def test_closed_form_matches_spec_formulas_and_least_squares():
    s = _random_stokes((7,))
    order = np.array([2, 0, 3, 1])  # any order of 0/45/90/135
    images = polarizer_images_from_stokes(s, QUAD[order])
    I0, I45, I90, I135 = (images[:, np.flatnonzero(order == k)[0]] for k in range(4))
    out = stokes_from_polarizer_images(images, QUAD[order])
    np.testing.assert_allclose(out[:, 0], 0.5 * (I0 + I45 + I90 + I135), atol=1e-14)
    np.testing.assert_allclose(out[:, 1], I0 - I90, atol=1e-14)
    np.testing.assert_allclose(out[:, 2], I45 - I135, atol=1e-14)
    # least squares at angles 1e-7 rad off the quad set gives the same answer
    noisy = images + RNG.normal(scale=0.01, size=images.shape)
    lsq = stokes_from_polarizer_images(noisy, QUAD[order] + 1e-7)
    np.testing.assert_allclose(stokes_from_polarizer_images(noisy, QUAD[order]), lsq, atol=1e-6)


def test_malus_law():
    beta, alpha = 0.7, np.linspace(0, np.pi, 9)
    s = np.array([2.0, 2 * np.cos(2 * beta), 2 * np.sin(2 * beta)])
    np.testing.assert_allclose(
        polarizer_images_from_stokes(s, alpha), 2 * np.cos(alpha - beta) ** 2
    )


def test_matches_polanalyser_least_squares():
    pa = pytest.importorskip("polanalyser", reason="polanalyser (test extra) is not installed")
    angles = np.deg2rad([0, 30, 60, 100, 150, 170])
    images = RNG.uniform(0, 1, (6, 8, 9))  # (N, H, W): arbitrary, inconsistent data
    ref = pa.calcStokes(images, angles)
    ours = stokes_from_polarizer_images(np.moveaxis(images, 0, -1), angles)
    np.testing.assert_allclose(ours, ref, atol=1e-12)
    np.testing.assert_allclose(aolp(ours), pa.cvtStokesToAoLP(ref), atol=1e-12)
    np.testing.assert_allclose(dolp(ours), pa.cvtStokesToDoLP(ref), atol=1e-12)


def test_aolp_dolp_definitions():
    s = np.array(
        [
            [1.0, 0.5, 0.0],
            [1.0, 0.0, 0.5],
            [1.0, -0.5, 0.0],
            [1.0, 0.0, -0.5],
            [2.0, 0.0, 0.0],
            [0.0, 0.3, 0.1],
            [-1.0, 0.3, 0.1],
        ]
    )
    np.testing.assert_allclose(aolp(s)[:4], [0, np.pi / 4, np.pi / 2, 3 * np.pi / 4])
    np.testing.assert_allclose(dolp(s), [0.5, 0.5, 0.5, 0.5, 0.0, 0.0, 0.0])
    a = aolp(_random_stokes((1000,)))
    assert np.all((a >= 0) & (a < np.pi))
    assert aolp(np.array([1.0, 1.0, -1e-300])) < np.pi


def test_torch_in_torch_out_and_gradients():
    s = torch.tensor(_random_stokes((4,)), requires_grad=True)
    images = polarizer_images_from_stokes(s, QUAD[:3] + 0.1)
    assert isinstance(images, torch.Tensor) and images.shape == (4, 3)
    back = stokes_from_polarizer_images(images, QUAD[:3] + 0.1)
    torch.testing.assert_close(back, s)
    assert torch.autograd.gradcheck(lambda x: dolp(x), (s,))
    assert torch.autograd.gradcheck(lambda x: aolp(x), (s,))
    im = torch.tensor(RNG.uniform(size=(3, 4)), requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: stokes_from_polarizer_images(x, QUAD), (im,))
    z = torch.zeros(2, 3, requires_grad=True)
    dolp(z).sum().backward()
    assert torch.isfinite(z.grad).all()


def test_distinct_angles_mod_pi():
    assert distinct_angles_mod_pi([0, np.pi, 2 * np.pi]) == 1
    assert distinct_angles_mod_pi(np.deg2rad([0, 45, 90, 135, 180])) == 4
    assert distinct_angles_mod_pi([0.0, math.pi - 1e-9, 1.0]) == 2


def test_bad_input_names_argument():
    with pytest.raises(InputError, match="angles_rad"):
        stokes_from_polarizer_images(np.ones((2, 3)), [0.0, np.pi, np.pi / 2])
    with pytest.raises(InputError, match="angles_rad"):
        stokes_from_polarizer_images(np.ones((2, 2)), [0.0, 1.0])
    with pytest.raises(InputError, match="images"):
        stokes_from_polarizer_images(np.ones((2, 3)), QUAD)
    bad = np.ones((2, 4))
    bad[1, 2] = np.nan
    with pytest.raises(InputError, match=r"images.*non-finite"):
        stokes_from_polarizer_images(bad, QUAD)
    with pytest.raises(InputError, match="extinction_ratio"):
        stokes_from_polarizer_images(np.ones((2, 4)), QUAD, extinction_ratio=0.5)
    with pytest.raises(InputError, match="stokes"):
        aolp(np.ones((3, 2)))
    with pytest.raises(InputError, match="stokes"):
        polarizer_images_from_stokes(np.ones((3, 2)), QUAD)
