"""The phase rule on analytic spheres rendered by the simulator, metals, rough surfaces and
hot sources that move with the camera.

Oracles: the exact sphere (hit points, normals, mirror rays computed here, not by the
simulator), :mod:`tpmvs.physics.phase` for the predicted AoLP per pixel, Mitsuba's
conductor Fresnel matrix, the paper's depolarizer D(ρ), the normal-incidence Fresnel
reflectance.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from tpmvs import physics, polarimetry
from tpmvs.cli.main import main
from tpmvs.geometry import normal_azimuth, pixel_grid, pixel_rays
from tpmvs.physics.phase import polarized_radiance, predicted_aolp
from tpmvs.simulate import HotSource, Sensor, SimConfig, load_object, thermal_cameras
from tpmvs.simulate.config import ALUMINIUM_ETA, camera_body, operator
from tpmvs.simulate.scene import placed_sources, render_thermal

SMALL = Sensor(width=80, height=64, pitch_um=48.0)
CFG = SimConfig(n_views=1, sensor=SMALL, n_average=4)  # NETD 40 mK, 4 frames per angle
SIZE = 0.15
ROOM = CFG.t_env_K


@pytest.fixture(scope="module")
def sphere():
    return load_object("sphere", size_m=SIZE)


def exact_sphere(mesh, cam):
    """Per pixel of ``cam``: hit mask, hit points, unit normals, view dirs, zenith θ, φ."""
    c = 0.5 * (mesh.bounds[0] + mesh.bounds[1])
    r = 0.5 * (mesh.bounds[1] - mesh.bounds[0])[0]
    o, d = pixel_rays(pixel_grid(cam.width, cam.height), cam.K, cam.R, cam.t)
    oc = o - c
    b = (oc * d).sum(-1)
    disc = b**2 - ((oc * oc).sum(-1) - r**2)
    t = -b - np.sqrt(np.maximum(disc, 0))
    x = o + t[..., None] * d
    n = (x - c) / r
    theta = np.arccos(np.clip(-(n * d).sum(-1), -1, 1))
    phi = normal_azimuth(n @ cam.R.T)
    return disc > 0, x, n, d, theta, phi


def render(mesh, config):
    cams = thermal_cameras(mesh, config)
    return cams, render_thermal(mesh, cams, config, progress=False)


def measured(out, config, i=0):
    s = polarimetry.stokes_from_polarizer_images(
        out["images"][i].astype(np.float64), config.angles_rad, config.extinction_ratio
    )
    return s, polarimetry.aolp(s)


def angle_err(a, b):
    e = np.mod(a - b, np.pi)
    return np.minimum(e, np.pi - e)


def noise_floor(config):
    """σ of the measured s1 (and s2) from four noisy polarizer images: s1 = I0 − I90."""
    from tpmvs.simulate.thermal import noise_sigma

    return np.sqrt(2.0) * noise_sigma(config)


@pytest.mark.parametrize(
    "t_object, offset", [(283.15, np.pi / 2), (318.15, 0.0)], ids=["cold", "warm"]
)
def test_sphere_aolp_is_phi_when_warm_and_phi_plus_90_when_cold(sphere, t_object, offset):
    """With NETD noise: wherever the polarized radiance is 8σ above the noise, the AoLP
    is within 45° (no pixel flipped) of φ (warm) or φ + π/2 (cold), and close to it."""
    cfg = dataclasses.replace(CFG, t_object_K=t_object)
    cams, out = render(sphere, cfg)
    hit, _, _, _, theta, phi = exact_sphere(sphere, cams[0])
    m = hit & out["masks"][0] & (theta < np.deg2rad(80))
    _, aolp = measured(out, cfg)
    lin = np.abs(polarized_radiance(theta, 1.5, t_object, physics.band_radiance(ROOM)))
    strong = m & (lin > 8 * noise_floor(cfg))
    assert strong.sum() > 300
    err = angle_err(aolp[strong], phi[strong] + offset)
    assert err.max() < np.pi / 4
    assert np.median(err) < np.deg2rad(3.0)


def test_sphere_with_a_hot_source_on_one_side_has_the_predicted_aolp_per_pixel(sphere):
    """A 333 K sphere to the object's right (in the first camera's view): mirror rays
    that reach it see more than the 318 K object emits, and there the AoLP turns by 90°.
    The predicted AoLP per pixel (exact mirror rays, physics.phase) matches the render,
    both phases hold many pixels, and the polarized radiance has the predicted size."""
    c = 0.5 * (sphere.bounds[0] + sphere.bounds[1])
    cfg = dataclasses.replace(CFG, sensor=Sensor(width=160, height=128, pitch_um=24.0))
    right = thermal_cameras(sphere, cfg)[0].R[0]  # the camera's +x axis in the world
    src = HotSource(tuple(c + 0.15 * right), 0.09, 333.15, drawn=False)
    cfg = dataclasses.replace(cfg, hot_sources=(src,))
    cams, out = render(sphere, cfg)
    hit, x, n, d, theta, phi = exact_sphere(sphere, cams[0])
    mirror = d - 2 * (d * n).sum(-1, keepdims=True) * n
    oc = x - np.asarray(src.center_m)
    b = (oc * mirror).sum(-1)
    closest = np.sqrt(np.maximum((oc * oc).sum(-1) - b**2, 0))  # ray-centre distance
    sees = (b < 0) & (closest < src.radius_m)
    L_in = np.where(sees, physics.band_radiance(src.t_K), physics.band_radiance(ROOM))
    clear = np.abs(closest - src.radius_m) > 0.1 * src.radius_m  # off the source's rim
    m = hit & out["masks"][0] & (theta < np.deg2rad(80)) & clear
    lin = polarized_radiance(theta, 1.5, cfg.t_object_K, L_in)
    strong = m & (np.abs(lin) > 8 * noise_floor(cfg))
    assert (strong & sees).sum() > 150 and (strong & ~sees).sum() > 1000
    _, aolp = measured(out, cfg)
    want = predicted_aolp(phi, theta, 1.5, cfg.t_object_K, L_in)
    err = angle_err(aolp[strong], want[strong])
    assert err.max() < np.pi / 4 and np.median(err) < np.deg2rad(3.0)
    # noise-free Stokes: the polarized radiance has the predicted size and sign
    s = physics.rotate_stokes(out["stokes"][0].astype(np.float64), -phi)  # back to p-first
    inner = m & (theta < np.deg2rad(65))
    np.testing.assert_allclose(s[..., 1][inner], lin[inner], rtol=0.03, atol=2e-3)


def test_aluminium_sphere_against_mitsuba_conductor_fresnel(sphere):
    """Emission ε = 1 − R and reflection R of the room, R from Mitsuba's polarized
    conductor Fresnel matrix (s-first: M00 = (R_s + R_p)/2, M01 = (R_s − R_p)/2)."""
    mi = pytest.importorskip("mitsuba", reason="mitsuba (test extra) is not installed")
    mi.set_variant("scalar_spectral_polarized")
    cfg = dataclasses.replace(CFG, eta=ALUMINIUM_ETA, netd_K=0.0)
    cams, out = render(sphere, cfg)
    hit, _, _, _, theta, phi = exact_sphere(sphere, cams[0])
    m = hit & out["masks"][0] & (theta < np.deg2rad(75))
    eta = mi.Complex2f(ALUMINIUM_ETA.real, ALUMINIUM_ETA.imag)
    M = np.array(
        [np.array(mi.mueller.specular_reflection(float(np.cos(t)), eta)) for t in theta[m]]
    )
    L, L_env = physics.band_radiance(cfg.t_object_K), physics.band_radiance(ROOM)
    s0 = (1 - M[:, 0, 0]) * L + M[:, 0, 0] * L_env
    s1 = M[:, 0, 1] * (L - L_env)
    s = physics.rotate_stokes(out["stokes"][0].astype(np.float64), -phi)[m]
    np.testing.assert_allclose(s[:, 0], s0, rtol=1e-4)
    # the mesh's facets turn the normal by up to ~1°: compare size and angle of the
    # linear part rather than s1 and s2 one by one
    np.testing.assert_allclose(np.hypot(s[:, 1], s[:, 2]), s1, rtol=0.02, atol=1e-4)
    assert np.all(s1 > 0)  # ε_p > ε_s: emission-dominated, AoLP = φ
    strong = s1 > 0.02
    assert strong.sum() > 100
    assert np.abs(0.5 * np.arctan2(s[strong, 2], s[strong, 1])).max() < np.deg2rad(2.0)
    # little emission: a 45 °C aluminium sphere is darker than 1.01 room radiance anywhere
    assert s[:, 0].max() < 1.01 * L_env


def test_aluminium_normal_incidence_is_the_textbook_metal_reflectance(sphere):
    cfg = dataclasses.replace(CFG, eta=ALUMINIUM_ETA, netd_K=0.0)
    cams, out = render(sphere, cfg)
    hit, _, _, _, theta, _ = exact_sphere(sphere, cams[0])
    k = np.argmin(np.where(hit & out["masks"][0], theta, np.inf))
    n_, kap = ALUMINIUM_ETA.real, ALUMINIUM_ETA.imag
    R0 = ((n_ - 1) ** 2 + kap**2) / ((n_ + 1) ** 2 + kap**2)
    L, L_env = physics.band_radiance(cfg.t_object_K), physics.band_radiance(ROOM)
    s0 = out["stokes"][0].reshape(-1, 3)[k, 0]
    assert theta.ravel()[k] < np.deg2rad(4)  # R(θ) − R(0) is below 1e-6 there
    assert s0 == pytest.approx((1 - R0) * L + R0 * L_env, rel=2e-5)


@pytest.mark.parametrize("d", [0.3, 1.0])
def test_depolarization_is_the_mix_of_identity_and_the_papers_depolarizer(sphere, d):
    cfg = dataclasses.replace(CFG, netd_K=0.0, t_object_K=330.0)
    _, smooth = render(sphere, cfg)
    _, rough = render(sphere, dataclasses.replace(cfg, depolarization=d))
    D = np.asarray(physics.depolarizer(1.0))[:3, :3]
    M = (1 - d) * np.eye(3) + d * D
    s = smooth["stokes"][0].reshape(-1, 3).astype(np.float64)
    np.testing.assert_allclose(rough["stokes"][0].reshape(-1, 3), s @ M.T, rtol=1e-5, atol=1e-5)
    dolp = polarimetry.dolp(rough["stokes"][0].astype(np.float64))
    m = smooth["masks"][0]
    ref = polarimetry.dolp(smooth["stokes"][0].astype(np.float64))
    np.testing.assert_allclose(dolp[m], (1 - d) * ref[m], atol=1e-6)


def test_camera_frame_sources_follow_every_view(sphere):
    cams = thermal_cameras(sphere, dataclasses.replace(CFG, n_views=5))
    axis = 0.5 * (sphere.bounds[0] + sphere.bounds[1])
    for src in (operator(), camera_body()):
        for cam in cams:
            (placed,) = placed_sources((src,), cam, cams[0], axis)
            assert not placed.camera_frame
            np.testing.assert_allclose(
                cam.R @ np.asarray(placed.center_m) + cam.t, src.center_m, atol=1e-12
            )


def test_a_source_behind_the_camera_lights_the_centre_of_every_view(sphere):
    """The mirror ray at normal incidence returns to the camera and meets a warm body
    centred behind it: the centre pixel gains R(0) (B(T) − B(T_env)), in every view."""
    body = HotSource((0.0, 0.0, -0.3), 0.2, 310.15, drawn=False, camera_frame=True)
    cfg = dataclasses.replace(CFG, n_views=3, netd_K=0.0)
    cams, plain = render(sphere, cfg)
    _, lit = render(sphere, dataclasses.replace(cfg, hot_sources=(body,)))
    R0 = ((1.5 - 1) / (1.5 + 1)) ** 2
    gain = R0 * (physics.band_radiance(310.15) - physics.band_radiance(ROOM))
    for i, cam in enumerate(cams):
        hit, _, _, _, theta, _ = exact_sphere(sphere, cam)
        k = np.unravel_index(np.argmin(np.where(hit, theta, np.inf)), theta.shape)
        diff = lit["stokes"][i][k][0] - plain["stokes"][i][k][0]
        assert diff == pytest.approx(gain, rel=2e-3)


def test_cli_records_the_new_options(tmp_path, capsys):
    out = tmp_path / "cli"
    argv = ["simulate", "tumbler", str(out), "--views", "2", "--resolution", "40", "32"]
    argv += ["--eta", "1.5", "aluminium", "--depolarization", "0.4", "0", "--quiet"]
    argv += ["--gradient", "330", "290", "--heated-base", "0.25", "--operator", "--camera-body"]
    assert main(argv) == 0
    sim = json.loads((out / "scene.json").read_text())["simulation"]
    assert sim["eta"] == [1.5, {"n": 31.3, "k": 104.1}]
    assert sim["depolarization"] == [0.4, 0.0]
    t = sim["temperature"]
    assert (t["kind"], t["profile"], t["decay"], t["t_bottom_K"]) == (
        "gradient",
        "heated_base",
        0.25,
        330,
    )
    assert t["z_top_m"] > t["z_bottom_m"]
    assert [s["camera_frame"] for s in sim["hot_sources"]] == [True, True]
    assert [s["t_K"] for s in sim["hot_sources"]] == [operator().t_K, camera_body().t_K]
    assert (out / "gt" / "vertex_temperature_K.npy").is_file()
    capsys.readouterr()


@pytest.mark.parametrize(
    "extra, fault",
    [
        (["--heated-base", "0.3"], "--heated-base"),
        (["--hot-spot", "330", "--gradient", "300", "310"], "--hot-spot"),
        (["--hot-spot-radius", "0.02"], "--hot-spot-radius"),
        (["--depolarization", "1.5"], "depolarization"),
        (["--eta", "3-1j"], "eta"),
    ],
)
def test_cli_refuses_bad_material_and_temperature_options(tmp_path, capsys, extra, fault):
    argv = ["simulate", "sphere", str(tmp_path / "x"), "--views", "1", "--quiet", *extra]
    assert main(argv) == 1
    assert fault in capsys.readouterr().err


def test_cli_names_an_unreadable_eta(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["simulate", "sphere", str(tmp_path / "x"), "--eta", "glassy"])
    assert "glassy" in capsys.readouterr().err


def test_bad_hot_sources_are_refused_by_name():
    from tpmvs.errors import InputError

    with pytest.raises(InputError, match="camera_frame"):
        HotSource((0.0, 0.0, -0.3), 0.2, 310.0, drawn=True, camera_frame=True)
    with pytest.raises(InputError, match="radius_m"):
        HotSource((0.0, 0.0, 1.0), 0.0, 310.0)
    with pytest.raises(InputError, match="t_K"):
        HotSource((0.0, 0.0, 1.0), 0.1, float("nan"))
