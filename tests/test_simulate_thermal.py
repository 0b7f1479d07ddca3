"""The thermal simulator against closed forms: AoLP = φ, DoLP = emission_dolp(θ, η),
nᵀt = 0 (the sign test of the whole project), reflections, noise, reproducibility."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tpmvs import physics, polarimetry
from tpmvs.geometry import normal_azimuth, pixel_grid, pixel_rays
from tpmvs.simulate import (
    HotSource,
    Sensor,
    SimConfig,
    hot_neighbour,
    load_object,
    thermal_cameras,
)
from tpmvs.simulate.raycast import MeshCaster
from tpmvs.simulate.scene import render_thermal

SMALL = Sensor(width=80, height=64, pitch_um=48.0)  # the Boson's field of view, 4x coarser
EXACT = SimConfig(n_views=3, sensor=SMALL, netd_K=0.0, reflect_env=False, reflect_self=False)
SIZE = 0.15


@pytest.fixture(scope="module")
def sphere():
    return load_object("sphere", size_m=SIZE)


def render(mesh, config):
    cams = thermal_cameras(mesh, config)
    return cams, render_thermal(mesh, cams, config, progress=False)


def read_back(out, config):
    s = polarimetry.stokes_from_polarizer_images(
        out["images"].astype(np.float64), config.angles_rad, config.extinction_ratio
    )
    return s, polarimetry.aolp(s), polarimetry.dolp(s)


def analytic_sphere(cam, mesh):
    """Exact ray-sphere hits of every pixel of ``cam``: mask, unit normals, zenith."""
    c = 0.5 * (mesh.bounds[0] + mesh.bounds[1])
    r = 0.5 * (mesh.bounds[1] - mesh.bounds[0])[0]
    o, d = pixel_rays(pixel_grid(cam.width, cam.height), cam.K, cam.R, cam.t)
    oc = o - c
    b = (oc * d).sum(-1)
    disc = b**2 - ((oc * oc).sum(-1) - r**2)
    t = -b - np.sqrt(np.maximum(disc, 0))
    n = (o + t[..., None] * d - c) / r
    return disc > 0, n, np.arccos(np.clip(-(n * d).sum(-1), -1, 1))


def angle_diff_mod_pi(a, b):
    d = np.mod(a - b, np.pi)
    return np.minimum(d, np.pi - d)


def test_sphere_aolp_is_normal_azimuth_and_dolp_is_closed_form(sphere):
    cams, out = render(sphere, EXACT)
    _, aolp, dolp = read_back(out, EXACT)
    for i, cam in enumerate(cams):
        m = out["masks"][i]
        n = out["normals"][i][m].astype(np.float64)
        o, d = pixel_rays(pixel_grid(cam.width, cam.height)[m], cam.K, cam.R, cam.t)
        theta = np.arccos(-(n * d).sum(-1))
        np.testing.assert_allclose(
            dolp[i][m], physics.emission_dolp(theta, 1.5), rtol=1e-4, atol=2e-7
        )
        ok = dolp[i][m] > 1e-3
        assert ok.sum() > 100
        phi = normal_azimuth(n @ cam.R.T)
        assert angle_diff_mod_pi(aolp[i][m][ok], phi[ok]).max() < 1e-4
        # independent of the mesh: the camera looks at the sphere's centre through the
        # principal point, so each true normal projects radially from the image centre
        # (the tessellated sphere's normals differ from the true ones by < 0.5°, which
        # turns φ most near the image centre, where the projected normal is short)
        uv = pixel_grid(cam.width, cam.height)[m] - cam.K[:2, 2]
        radial = np.mod(np.arctan2(uv[:, 1], uv[:, 0]), np.pi)
        far = ok & (np.linalg.norm(uv, axis=1) > 4)
        assert angle_diff_mod_pi(aolp[i][m][far], radial[far]).max() < 5e-3


def test_sphere_tangent_constraint_sign(sphere):
    """SPEC §1: t_i(φ) = sin φ r1 − cos φ r2 with φ = AoLP read back from the images is
    orthogonal to the true normal at every masked pixel with DoLP above noise."""
    cams, out = render(sphere, EXACT)
    _, aolp, dolp = read_back(out, EXACT)
    for i, cam in enumerate(cams):
        m = out["masks"][i] & (dolp[i] > 1e-3)
        phi = aolp[i][m]
        t = np.sin(phi)[:, None] * cam.R[0] - np.cos(phi)[:, None] * cam.R[1]
        n = out["normals"][i][m].astype(np.float64)
        assert np.abs((n * t).sum(-1)).max() < 1e-4
        # the paper's r1 cos φ' − r2 sin φ', with φ' = π/2 − φ measured from the vertical
        # image axis, is the same line
        phi_v = np.pi / 2 - phi
        t2 = np.cos(phi_v)[:, None] * cam.R[0] - np.sin(phi_v)[:, None] * cam.R[1]
        assert np.abs(np.abs((t * t2).sum(-1)) - 1).max() < 1e-9


def test_sphere_normals_match_analytic_sphere(sphere):
    cams, out = render(sphere, EXACT)
    for i, cam in enumerate(cams):
        inside, n_true, _ = analytic_sphere(cam, sphere)
        m = out["masks"][i]
        assert (m != inside).mean() < 0.01  # the icosphere differs only along the rim
        both = m & inside
        cos = (out["normals"][i][both] * n_true[both]).sum(-1)
        err = np.arccos(np.clip(cos, -1, 1))
        assert err.max() < np.deg2rad(1.0) and np.median(err) < np.deg2rad(0.1)
        assert np.isnan(out["normals"][i][~m]).all()


def test_background_is_environment_radiance(sphere):
    _, out = render(sphere, EXACT)
    bg = out["images"][~out["masks"]]
    np.testing.assert_allclose(bg, physics.band_radiance(EXACT.t_env_K) / 2, rtol=1e-6)


def test_env_reflection_dolp_shrinks_towards_t_env_and_flips_when_colder(sphere):
    base = dataclasses.replace(EXACT, reflect_env=True, n_views=1)
    cams, ref = render(sphere, base)
    m = ref["masks"][0]
    _, aolp0, _ = read_back(ref, base)
    means = []
    for t_obj in (318.15, 308.15, 300.15):
        _, out = render(sphere, dataclasses.replace(base, t_object_K=t_obj))
        means.append(read_back(out, base)[2][0][m].mean())
    assert means[0] > means[1] > means[2] > 0
    cold = dataclasses.replace(base, t_object_K=280.15)
    _, out = render(sphere, cold)
    _, aolp, dolp = read_back(out, cold)
    ok = m & (dolp[0] > 1e-3)
    assert angle_diff_mod_pi(aolp[0][ok], aolp0[0][ok] + np.pi / 2).max() < 2e-3


def test_dolp_with_reflection_matches_kirchhoff_mixture(sphere):
    cfg = dataclasses.replace(EXACT, reflect_env=True, n_views=1)
    cams, out = render(sphere, cfg)
    _, _, dolp = read_back(out, cfg)
    cam, m = cams[0], out["masks"][0]
    n = out["normals"][0][m].astype(np.float64)
    _, d = pixel_rays(pixel_grid(cam.width, cam.height)[m], cam.K, cam.R, cam.t)
    theta = np.arccos(-(n * d).sum(-1))
    L, Le = physics.band_radiance(cfg.t_object_K), physics.band_radiance(cfg.t_env_K)
    rs, rp = physics.fresnel_rs(theta, 1.5), physics.fresnel_rp(theta, 1.5)
    eps_s, eps_p = 1 - rs, 1 - rp
    s0 = 0.5 * (eps_s + eps_p) * L + 0.5 * (rs + rp) * Le
    expected = 0.5 * (eps_p - eps_s) * (L - Le) / s0
    np.testing.assert_allclose(dolp[0][m], expected, rtol=1e-4, atol=2e-7)


def test_convex_object_sees_no_self_reflection(sphere):
    _, a = render(sphere, dataclasses.replace(EXACT, reflect_env=True))
    _, b = render(sphere, dataclasses.replace(EXACT, reflect_env=True, reflect_self=True))
    np.testing.assert_array_equal(a["images"], b["images"])


def test_hot_point_source_adds_fresnel_reflection_where_mirror_ray_hits_it(sphere):
    cfg = dataclasses.replace(EXACT, reflect_env=True, n_views=1)
    cams, plain = render(sphere, cfg)
    cam = cams[0]
    c = 0.5 * (sphere.bounds[0] + sphere.bounds[1])
    to_cam = (cam.center - c) / np.linalg.norm(cam.center - c)
    a = np.deg2rad(70.0)  # beside the sphere, 70° round the vertical from the camera
    rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    src = HotSource(tuple(c + 0.15 * rot @ to_cam), 0.05, 373.15)
    _, hot = render(sphere, dataclasses.replace(cfg, hot_sources=(src,)))
    m = plain["masks"][0]
    n = plain["normals"][0][m].astype(np.float64)
    _, d = pixel_rays(pixel_grid(cam.width, cam.height)[m], cam.K, cam.R, cam.t)
    _, n_true, _ = analytic_sphere(cam, sphere)
    mirror = d - 2 * (d * n).sum(-1)[:, None] * n
    r = 0.5 * (sphere.bounds[1] - sphere.bounds[0])[0]
    p = c + r * n_true[m]  # analytic hit points
    oc = p - np.asarray(src.center_m)
    b = (oc * mirror).sum(-1)
    disc = b**2 - ((oc * oc).sum(-1) - src.radius_m**2)
    sees = (disc > 0) & (-b > 0)
    excess = (hot["stokes"][0][m, 0] - plain["stokes"][0][m, 0]).astype(np.float64)
    assert 5 < sees.sum() < m.sum()
    margin = np.abs(np.sqrt(np.abs(disc)) / src.radius_m) > 0.05  # away from the source's rim
    assert np.array_equal(excess[margin] > 1e-3, sees[margin])
    th = np.arccos(-(n * d).sum(-1))[sees & margin]
    r_plus = 0.5 * (physics.fresnel_rs(th, 1.5) + physics.fresnel_rp(th, 1.5))
    dL = physics.band_radiance(373.15) - physics.band_radiance(cfg.t_env_K)
    np.testing.assert_allclose(excess[sees & margin], r_plus * dL, rtol=1e-4)


def test_per_part_refractive_index_on_tumbler():
    mesh = load_object("tumbler", size_m=SIZE)
    cfg = dataclasses.replace(EXACT, n_views=1, eta=(1.4, 2.2), elevation_deg=30.0)
    cams, out = render(mesh, cfg)
    _, _, dolp = read_back(out, cfg)
    cam = cams[0]
    o, d = pixel_rays(pixel_grid(cam.width, cam.height).reshape(-1, 2), cam.K, cam.R, cam.t)
    part = MeshCaster(mesh).cast(o, d).part.reshape(cam.height, cam.width)
    n = out["normals"][0].astype(np.float64)
    theta = np.arccos(np.clip(-(n * d.reshape(n.shape)).sum(-1), -1, 1))
    for p, eta in ((0, 1.4), (1, 2.2)):
        sel = part == p
        assert sel.sum() > 50
        np.testing.assert_allclose(
            dolp[0][sel], physics.emission_dolp(theta[sel], eta), rtol=1e-4, atol=2e-7
        )


def test_extinction_ratio_is_undone_by_polarimetry(sphere):
    cfg = dataclasses.replace(EXACT, extinction_ratio=20.0, n_views=1)
    _, out = render(sphere, cfg)
    s, _, _ = read_back(out, cfg)
    np.testing.assert_allclose(s, out["stokes"], rtol=1e-5, atol=1e-5)
    # a leaky polarizer lowers the modulation of the raw images
    ideal = polarimetry.stokes_from_polarizer_images(out["images"], cfg.angles_rad)
    m = out["masks"][0]
    assert (polarimetry.dolp(ideal)[0][m] < polarimetry.dolp(s)[0][m] + 1e-9).all()


def test_noise_sigma_is_netd_times_slope_and_dolp_within_noise(sphere):
    cfg = dataclasses.replace(EXACT, netd_K=0.04, n_average=4, n_views=2)
    _, noisy = render(sphere, cfg)
    _, clean = render(sphere, dataclasses.replace(cfg, netd_K=0.0))
    slope = physics.band_radiance(cfg.t_env_K + 0.01) - physics.band_radiance(cfg.t_env_K - 0.01)
    sigma = 0.04 * slope / 0.02 / np.sqrt(4)
    resid = (noisy["images"] - clean["images"]).astype(np.float64)
    assert abs(resid.std() / sigma - 1) < 0.03
    assert abs(resid.mean()) < 4 * sigma / np.sqrt(resid.size)
    _, _, d_noisy = read_back(noisy, cfg)
    _, _, d_clean = read_back(clean, cfg)
    m = clean["masks"]
    # DoLP error ≈ √2 σ / s0 (s1, s2 are differences of two images)
    z = (d_noisy[m] - d_clean[m]) / (np.sqrt(2) * sigma / clean["stokes"][..., 0][m])
    assert np.abs(z).max() < 5.5 and 0.7 < z.std() < 1.3


def test_same_seed_same_images_other_seed_other_noise(sphere):
    cfg = dataclasses.replace(EXACT, netd_K=0.04, n_views=2)
    _, a = render(sphere, cfg)
    _, b = render(sphere, cfg)
    _, c = render(sphere, dataclasses.replace(cfg, seed=1))
    np.testing.assert_array_equal(a["images"], b["images"])
    assert not np.array_equal(a["images"], c["images"])
    assert not np.array_equal(a["images"][0], a["images"][1])  # views draw their own noise


def test_drawn_hot_source_occludes_the_object_and_shows_its_radiance(sphere):
    cfg = dataclasses.replace(EXACT, n_views=1)
    cams, plain = render(sphere, cfg)
    cam = cams[0]
    c = 0.5 * (sphere.bounds[0] + sphere.bounds[1])
    src = HotSource(
        tuple(c + 0.3 * (cam.center - c) / np.linalg.norm(cam.center - c) + 0.035 * cam.R[0]),
        0.01,
        350.0,
    )
    _, hot = render(sphere, dataclasses.replace(cfg, hot_sources=(src,)))
    o, d = pixel_rays(pixel_grid(cam.width, cam.height), cam.K, cam.R, cam.t)
    oc = o - np.asarray(src.center_m)
    b = (oc * d).sum(-1)
    front = b**2 - ((oc * oc).sum(-1) - src.radius_m**2) > 0
    assert 5 < (front & plain["masks"][0]).sum() and (front & ~plain["masks"][0]).sum() > 5
    np.testing.assert_array_equal(hot["masks"][0], plain["masks"][0] & ~front)
    np.testing.assert_allclose(hot["images"][0][front], physics.band_radiance(350.0) / 2, rtol=1e-6)
    assert np.isnan(hot["normals"][0][front]).all()
    hidden = dataclasses.replace(src, drawn=False)
    _, undrawn = render(sphere, dataclasses.replace(cfg, hot_sources=(hidden,)))
    np.testing.assert_array_equal(undrawn["masks"][0], plain["masks"][0])


def test_lab_fixed_sources_keep_their_place_in_the_camera_frame(sphere):
    from tpmvs.simulate.scene import placed_sources

    cfg = dataclasses.replace(EXACT, n_views=5, hot_sources=(hot_neighbour(SIZE),))
    cams = thermal_cameras(sphere, cfg)
    axis = 0.5 * (sphere.bounds[0] + sphere.bounds[1])
    seen = []
    for cam in cams:
        (src,) = placed_sources(cfg.hot_sources, cam, cams[0], axis)
        seen.append(cam.R @ np.asarray(src.center_m) + cam.t)
    np.testing.assert_allclose(seen, np.repeat(seen[:1], 5, axis=0), atol=1e-12)
    # beside the object, just outside the frame
    u = cams[0].K @ seen[0]
    assert not 0 <= u[0] / u[2] < cfg.sensor.width
    world = HotSource((0.1, 0.2, 0.3), 0.01, 350.0)
    assert placed_sources((world,), cams[2], cams[0], axis) == (world,)
