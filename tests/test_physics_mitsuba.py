"""Fresnel/Mueller matrices against Mitsuba 3's ``mitsuba.mueller`` (test extra).

Frame map (docs/conventions.md §Mitsuba), checked below:

- Image frame. Mitsuba's Stokes basis for light travelling along ``w`` is
  ``(x, w × x)``, right-handed about the propagation direction. Ours is
  ``(+u, +v)``, right-handed about the *viewing* direction (+z_cam), and light
  reaching the camera travels along −z_cam. With the same first axis +u,
  ``s_ours = Q s_mitsuba``, ``Q = diag(1, 1, −1, −1)``: s2 (and s3) flip, and a
  polarizer at Mitsuba angle a sits at our angle −a.
- Surface frame. Mitsuba's Fresnel matrices are s-first; ours are p-first:
  ``M_ours = P M_mitsuba P``, ``P = diag(1, −1, 1, −1)``.
"""

from __future__ import annotations

import numpy as np
import pytest

from tpmvs.physics import (
    brewster_angle,
    depolarizer,
    reflection_mueller,
    rotator,
    transmission_mueller,
)
from tpmvs.polarimetry import polarizer_matrix

mi = pytest.importorskip("mitsuba", reason="mitsuba (test extra) is not installed")
pytestmark = pytest.mark.mitsuba

P = np.diag([1.0, -1.0, 1.0, -1.0])
Q = np.diag([1.0, 1.0, -1.0, -1.0])
RNG = np.random.default_rng(3)


@pytest.fixture(scope="module", autouse=True)
def variant():
    mi.set_variant("scalar_spectral_polarized")


def _eta_mi(eta):
    return mi.Complex2f(eta.real, eta.imag) if isinstance(eta, complex) else float(eta)


def _cases():
    out = []
    for _ in range(12):
        eta = float(RNG.uniform(1.05, 3.0))
        b = float(np.arctan(eta))
        out += [(float(RNG.uniform(0, b - 0.02)), eta), (float(RNG.uniform(b + 0.02, 1.55)), eta)]
    return out


@pytest.mark.parametrize("theta, eta", _cases())
def test_reflection_both_sides_of_brewster(theta, eta):
    ours = reflection_mueller(theta, eta)
    theirs = P @ np.array(mi.mueller.specular_reflection(np.cos(theta), _eta_mi(eta))) @ P
    np.testing.assert_allclose(ours, theirs, atol=1e-6)
    assert np.sign(ours[2, 2]) == (-1 if theta < brewster_angle(eta) else 1)


def test_reflection_complex_eta():
    for _ in range(20):
        theta = float(RNG.uniform(0, 1.55))
        eta = complex(RNG.uniform(0.3, 3.0), RNG.uniform(0.0, 6.0))
        theirs = P @ np.array(mi.mueller.specular_reflection(np.cos(theta), _eta_mi(eta))) @ P
        np.testing.assert_allclose(reflection_mueller(theta, eta), theirs, atol=1e-6)


@pytest.mark.parametrize("theta, eta", _cases()[:10])
def test_transmission(theta, eta):
    theirs = P @ np.array(mi.mueller.specular_transmission(np.cos(theta), eta)) @ P
    np.testing.assert_allclose(transmission_mueller(theta, eta), theirs, atol=1e-6)


def test_rotator_is_mitsuba_rotator_of_opposite_angle():
    for phi in RNG.uniform(-3, 3, 10):
        m = np.array(mi.mueller.rotator(float(phi)))
        np.testing.assert_allclose(
            rotator(phi), np.array(mi.mueller.rotator(float(-phi))), atol=1e-6
        )
        np.testing.assert_allclose(rotator(phi), Q @ m @ Q, atol=1e-6)


def test_linear_polarizer_and_handedness():
    lp = mi.mueller.linear_polarizer(1.0)
    for a in RNG.uniform(0, np.pi, 10):
        m = Q @ np.array(mi.mueller.rotated_element(float(-a), lp)) @ Q
        np.testing.assert_allclose(m[0, :3], polarizer_matrix([a])[0], atol=1e-6)


def test_stokes_basis_geometry():
    # Linear light at our angle α, travelling towards the camera (−z_cam), is
    # horizontal in the Mitsuba basis along its own E-field direction.
    w = mi.Vector3f(0, 0, -1)
    for a in RNG.uniform(0, np.pi, 8):
        e = mi.Vector3f(float(np.cos(a)), float(np.sin(a)), 0.0)
        s_ours = np.array([1.0, np.cos(2 * a), np.sin(2 * a), 0.0])
        to_e = np.array(mi.mueller.rotate_stokes_basis(w, mi.Vector3f(1, 0, 0), e))
        np.testing.assert_allclose(to_e @ (Q @ s_ours), [1, 1, 0, 0], atol=1e-6)


def test_depolarizer():
    for rho in (0.0, 0.3, 1.0):
        np.testing.assert_allclose(
            depolarizer(rho), np.array(mi.mueller.depolarizer(rho)), atol=1e-7
        )
