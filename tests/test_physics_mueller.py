"""Mueller matrices of the paper: identities that any sign slip breaks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tpmvs.errors import InputError
from tpmvs.physics import (
    depolarizer,
    emission_dolp,
    emission_mueller,
    fresnel_rp,
    fresnel_rs,
    reflection_mueller,
    rotate_stokes,
    rotator,
    transmission_mueller,
)
from tpmvs.polarimetry import aolp, dolp

RNG = np.random.default_rng(11)


def test_rotator_group_and_rotate_stokes():
    a, b = RNG.uniform(-3, 3, 20), RNG.uniform(-3, 3, 20)
    np.testing.assert_allclose(rotator(a) @ rotator(b), rotator(a + b), atol=1e-12)
    np.testing.assert_allclose(rotator(np.pi), np.broadcast_to(np.eye(4), (4, 4)), atol=1e-12)
    s = RNG.normal(size=(20, 4))
    np.testing.assert_allclose(rotate_stokes(s, a), (rotator(a) @ s[..., None])[..., 0])
    np.testing.assert_allclose(rotate_stokes(s[:, :3], a), rotate_stokes(s, a)[:, :3])
    with pytest.raises(InputError, match="s"):
        rotate_stokes(np.zeros((3, 2)), 0.0)


def test_rotate_stokes_sets_aolp():
    phi = RNG.uniform(0, np.pi, 50)
    s = np.stack([np.ones(50), 0.2 * np.ones(50), np.zeros(50)], -1)
    np.testing.assert_allclose(aolp(rotate_stokes(s, phi)), phi, atol=1e-12)


def test_reflection_is_a_pure_mueller_matrix():
    theta, eta = RNG.uniform(0, 1.5, 30), RNG.uniform(0.5, 3, 30) + 1j * RNG.uniform(0, 3, 30)
    M = reflection_mueller(theta, eta)
    # Mueller–Jones: M00² = M01² + M22² + M23² for a non-depolarizing interface
    lhs = M[:, 0, 0] ** 2
    np.testing.assert_allclose(lhs, M[:, 0, 1] ** 2 + M[:, 2, 2] ** 2 + M[:, 2, 3] ** 2, atol=1e-12)
    Rs, Rp = fresnel_rs(theta, eta), fresnel_rp(theta, eta)
    np.testing.assert_allclose(M[:, 0, 1], 0.5 * (Rp - Rs), atol=1e-14)


def test_reflection_plus_transmission_conserves_power():
    theta, eta = RNG.uniform(0, 1.5, 30), RNG.uniform(1.05, 3, 30)
    tot = reflection_mueller(theta, eta) + transmission_mueller(theta, eta)
    np.testing.assert_allclose(tot[:, 0, :2], np.tile([1.0, 0.0], (30, 1)), atol=1e-12)


def test_kirchhoff_equilibrium_is_unpolarized():
    # emission at T plus reflection of surroundings at the same T = black body
    theta, eta = RNG.uniform(0, 1.5, 30), RNG.uniform(1.05, 3, 30) + 0.5j
    B = np.array([1.0, 0, 0, 0])
    total = (emission_mueller(theta, eta) + reflection_mueller(theta, eta)) @ B
    np.testing.assert_allclose(total, np.tile(B, (30, 1)), atol=1e-12)


def test_emission_mueller_is_p_polarized_with_paper_dolp():
    theta, eta = RNG.uniform(0.05, 1.5, 30), RNG.uniform(1.05, 3, 30)
    s = emission_mueller(theta, eta) @ np.array([1.0, 0, 0, 0])
    assert np.all(s[:, 1] > 0)
    np.testing.assert_allclose(dolp(s[:, :3]), emission_dolp(theta, eta), atol=1e-12)
    np.testing.assert_allclose(aolp(s[:, :3]), 0.0, atol=1e-12)


def test_depolarizer_matrix():
    D = depolarizer(np.array([0.2, 0.9]))
    assert D.shape == (2, 4, 4)
    np.testing.assert_array_equal(D[1], np.diag([0.9, 0, 0, 0]))


def test_transmission_rejects_complex_eta():
    with pytest.raises(InputError, match="eta"):
        transmission_mueller(0.3, 1.5 + 0.1j)


def test_mueller_torch_gradcheck_and_kind():
    theta = torch.tensor([0.2, 0.8, 1.3], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: reflection_mueller(t, 1.5), (theta,))
    assert torch.autograd.gradcheck(lambda t: transmission_mueller(t, 1.5), (theta,))
    assert torch.autograd.gradcheck(lambda t: rotator(t), (theta,))
    m = emission_mueller(theta.detach().float(), 1.5)
    assert isinstance(m, torch.Tensor) and m.shape == (3, 4, 4) and m.dtype == torch.float32
