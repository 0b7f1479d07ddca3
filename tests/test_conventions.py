"""One test per convention of SPEC §1 (docs/conventions.md has the worked examples)."""

from __future__ import annotations

import numpy as np
import pytest

from tpmvs.geometry import (
    camera_center,
    look_at,
    normal_azimuth,
    pixel_grid,
    pixel_rays,
    project,
    to_camera,
    zenith_angle,
)
from tpmvs.physics import (
    band_radiance,
    depolarizer,
    opaque_body_stokes,
    planck_radiance,
    reflection_mueller,
    rotate_stokes,
    snell,
    transmission_mueller,
)
from tpmvs.polarimetry import (
    aolp,
    dolp,
    polarizer_images_from_stokes,
    stokes_from_polarizer_images,
)

K = np.array([[400.0, 0, 160.0], [0, 400.0, 128.0], [0, 0, 1]])
RNG = np.random.default_rng(1)


def _jones_stokes(E):
    """Naive reference: Stokes of a Jones vector E = (E_u, E_v) in the image basis."""
    Eu, Ev = E[..., 0], E[..., 1]
    return np.stack(
        [abs(Eu) ** 2 + abs(Ev) ** 2, abs(Eu) ** 2 - abs(Ev) ** 2, 2 * (Eu * Ev.conj()).real],
        axis=-1,
    )


def _wrap_pi(x):
    return (x + np.pi / 2) % np.pi - np.pi / 2


def test_camera_frame_is_opencv():
    R, t = np.eye(3), np.zeros(3)
    uv, depth = project(np.array([[0.1, 0, 1], [0, 0.1, 1], [0, 0, 2]]), K, R, t)
    assert uv[0, 0] > K[0, 2] and uv[0, 1] == K[1, 2]  # +x is to the right (+u)
    assert uv[1, 1] > K[1, 2] and uv[1, 0] == K[0, 2]  # +y is down (+v)
    assert depth[2] == 2.0  # +z is forward, into the scene


def test_extrinsics_world_to_camera():
    R, t = look_at(eye=(1.0, -2.0, 0.5), target=(0, 0, 0))
    x = RNG.normal(size=(5, 3))
    np.testing.assert_allclose(to_camera(x, R, t), x @ R.T + t)
    np.testing.assert_allclose(camera_center(R, t), [1.0, -2.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(-R.T @ t, [1.0, -2.0, 0.5], atol=1e-12)


def test_pixel_centres_and_rays():
    g = pixel_grid(4, 3)
    np.testing.assert_array_equal(g[2, 3], [3, 2])  # (u, v) = (column, row)
    R, t = look_at(eye=(0.3, -1.5, 0.4), target=(0, 0, 0))
    uv = np.array([[0.0, 0.0], [10.0, 7.0], [159.5, 127.25]])
    o, d = pixel_rays(uv, K, R, t)
    ref = (R.T @ np.linalg.solve(K, np.c_[uv, np.ones(3)].T)).T
    np.testing.assert_allclose(d, ref / np.linalg.norm(ref, axis=1, keepdims=True))
    back, _ = project(o + 2.0 * d, K, R, t)
    np.testing.assert_allclose(back, uv, atol=1e-9)  # pixel (u, v) is centred on (u, v)


def test_polarizer_angle_and_stokes_formulas_against_jones():
    E = RNG.normal(size=(20, 2)) + 1j * RNG.normal(size=(20, 2))
    s = _jones_stokes(E)
    for alpha in np.linspace(0, np.pi, 7):
        axis = np.array([np.cos(alpha), np.sin(alpha)])  # from +u towards +v
        malus = np.abs(E @ axis) ** 2
        # SPEC: I(α) = ½ (s0 + s1 cos 2α + s2 sin 2α) (of the linear part; unpolarized halves)
        np.testing.assert_allclose(polarizer_images_from_stokes(s, [alpha])[:, 0], malus)
    quad = np.deg2rad([0, 45, 90, 135])
    I = polarizer_images_from_stokes(s, quad)
    np.testing.assert_allclose(stokes_from_polarizer_images(I, quad), s, atol=1e-12)
    np.testing.assert_allclose(s[:, 1], I[:, 0] - I[:, 2], atol=1e-12)
    np.testing.assert_allclose(s[:, 2], I[:, 1] - I[:, 3], atol=1e-12)


def test_aolp_dolp_of_a_linear_field():
    beta = RNG.uniform(0, np.pi, 50)
    E = np.stack([np.cos(beta), np.sin(beta)], -1) + 0j  # field along angle β in the image
    s = _jones_stokes(E)
    np.testing.assert_allclose(aolp(s), beta, atol=1e-12)
    partly = s * [1, 0.3, 0.3]  # 30 % polarized
    np.testing.assert_allclose(dolp(partly), 0.3)
    assert dolp(np.array([0.0, 0.1, 0.0])) == 0.0


def test_normal_azimuth_in_the_image():
    # the image-plane direction of a normal, as seen by projecting p and p + εn
    R, t = look_at(eye=(0.0, -1.0, 0.3), target=(0, 0, 0))
    p = camera_center(R, t) + 0.8 * R[2]  # on the optical axis: no perspective skew
    for _ in range(10):
        n = RNG.normal(size=3)
        n /= np.linalg.norm(n)
        (uv0, uv1), _ = project(np.stack([p, p + 1e-7 * n]), K, R, t)
        du = uv1 - uv0
        phi = normal_azimuth(R @ n)
        assert 0 <= phi < np.pi
        assert abs(_wrap_pi(np.arctan2(du[1], du[0]) - phi)) < 1e-6
    np.testing.assert_allclose(
        normal_azimuth(np.array([[1.0, 1, -1], [-1, 1, -1]])), [np.pi / 4, 3 * np.pi / 4]
    )


def test_zenith_angle_is_normal_to_viewer():
    center = np.array([0.0, 0.0, 5.0])
    theta = RNG.uniform(0, 1.5, 20)
    n = np.stack([np.sin(theta), np.zeros(20), np.cos(theta)], -1)
    np.testing.assert_allclose(zenith_angle(n, np.zeros((20, 3)), center), theta, atol=1e-12)


def test_thermal_emission_is_p_polarized_aolp_equals_phi():
    phi = RNG.uniform(0, np.pi, 30)
    s = rotate_stokes(opaque_body_stokes(np.full(30, 1.0), 1.5, 318.15, 296.15), phi)
    np.testing.assert_allclose(aolp(s), phi, atol=1e-12)
    # the strongest polarizer transmission is along the projected normal
    for s_i, phi_i in zip(s, phi):
        along, across = polarizer_images_from_stokes(s_i, [phi_i, phi_i + np.pi / 2])
        assert along > across


def test_visible_light_pi_over_two_ambiguity():
    phi, theta, unpol = 0.6, 0.8, np.array([1.0, 0, 0, 0])
    specular = rotate_stokes((reflection_mueller(theta, 1.5) @ unpol)[:3], phi)
    diffuse_in = depolarizer(0.8) @ transmission_mueller(theta, 1.5) @ unpol
    # the scattered light leaves the body at the internal angle θ_t
    out = transmission_mueller(snell(theta, 1.5), 1 / 1.5) @ diffuse_in
    diffuse = rotate_stokes(out[:3], phi)
    assert aolp(diffuse) == pytest.approx(phi)  # diffuse-dominated: AoLP = φ
    assert aolp(specular) == pytest.approx(phi + np.pi / 2)  # specular: φ + π/2


def test_projected_tangent_is_orthogonal_to_normal():
    for _ in range(20):
        eye = RNG.normal(size=3) * 2
        R, t = look_at(eye=eye, target=RNG.normal(size=3) * 0.1)
        n = RNG.normal(size=3)
        n /= np.linalg.norm(n)
        phi = normal_azimuth(R @ n)
        t_i = np.sin(phi) * R[0] - np.cos(phi) * R[1]
        assert abs(n @ t_i) < 1e-12
        wrong = np.sin(phi + np.pi / 2) * R[0] - np.cos(phi + np.pi / 2) * R[1]
        assert abs(n @ wrong) > 1e-6 or abs((R @ n)[:2]).max() < 1e-6
        # the paper's form, its φ measured from the vertical image axis: the same line
        phi_paper = np.pi / 2 - phi
        paper = R[0] * np.cos(phi_paper) - R[1] * np.sin(phi_paper)
        np.testing.assert_allclose(np.cross(paper, t_i), 0, atol=1e-12)


def test_sphere_chain_physics_to_tangent():
    # analytic sphere → emission Stokes → 4 polarizer images → Stokes → AoLP → TSC
    R, t = look_at(eye=(0.0, -0.6, 0.2), target=(0, 0, 0))
    o, d = pixel_rays(pixel_grid(320, 256).reshape(-1, 2), K, R, t)
    r = 0.1
    b = (o * d).sum(-1)
    disc = b**2 - ((o * o).sum(-1) - r**2)
    hit = disc > 1e-6
    x = o[hit] + (-b[hit] - np.sqrt(disc[hit]))[:, None] * d[hit]
    n = x / r
    theta = zenith_angle(n, x, camera_center(R, t))
    phi = normal_azimuth(n @ R.T)
    s = rotate_stokes(opaque_body_stokes(theta, 1.5, 318.15, 296.15), phi)
    quad = np.deg2rad([0, 45, 90, 135])
    s_back = stokes_from_polarizer_images(polarizer_images_from_stokes(s, quad), quad)
    keep = dolp(s_back) > 1e-3
    a = aolp(s_back[keep])
    tangent = np.sin(a)[:, None] * R[0] - np.cos(a)[:, None] * R[1]
    assert keep.sum() > 1000
    assert np.abs((n[keep] * tangent).sum(-1)).max() < 1e-4


def test_radiance_units():
    h, c, k = 6.62607015e-34, 299792458.0, 1.380649e-23
    lam, T = 10e-6, 300.0
    naive = 2 * h * c**2 / lam**5 / (np.exp(h * c / (lam * k * T)) - 1)
    assert planck_radiance(lam, T) == pytest.approx(naive, rel=1e-12)  # W m^-2 sr^-1 m^-1
    assert planck_radiance(lam, T) * 1e-6 == pytest.approx(9.92, rel=1e-3)  # per µm
    sigma = 2 * np.pi**5 * k**4 / (15 * h**3 * c**2)
    assert band_radiance(T, 1e-8, 1.0) == pytest.approx(sigma * T**4 / np.pi, rel=1e-7)
    assert 0.3 < band_radiance(T) / (sigma * T**4 / np.pi) < 0.4  # 8–14 µm share at 300 K
