"""Visible-light polarisation rendering (tpmvs.simulate.visible).

Oracles: the analytic sphere (normals, azimuth φ, zenith θ), the mirror
geometry of the window light (where the highlight must be), the SPEC §1
polarizer law I(α) = ½(s0 + s1 cos 2α + s2 sin 2α), and the rigid-rig algebra.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from tpmvs.errors import InputError
from tpmvs.geometry import Camera, look_at, pixel_grid, pixel_rays

pytest.importorskip("mitsuba")
pytestmark = pytest.mark.mitsuba

from tpmvs.polarimetry import aolp, dolp  # noqa: E402
from tpmvs.simulate.visible import (  # noqa: E402
    VISIBLE_F_PX,
    render_visible,
    visible_cameras,
)

RADIUS = 0.05
LIGHT_DIR = np.array([1.0, -1.0, 0.3]) / np.linalg.norm([1.0, -1.0, 0.3])


def _sphere_camera(W: int = 64, H: int = 48) -> Camera:
    R, t = look_at([0.0, -0.6, 0.0], [0, 0, 0], [0, 0, 1])
    f = W / (2 * np.tan(np.deg2rad(6.0)))
    K = np.array([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1]])
    return Camera(K=K, R=R, t=t, width=W, height=H)


def _sphere_hits(cam: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Analytic sphere at the origin: (hit mask, world normals, view directions)."""
    o, d = pixel_rays(pixel_grid(cam.width, cam.height), cam.K, cam.R, cam.t)
    b = (o * d).sum(-1)
    disc = b**2 - ((o * o).sum(-1) - RADIUS**2)
    depth = -b - np.sqrt(np.clip(disc, 0, None))
    return disc > 0, (o + depth[..., None] * d) / RADIUS, d


def _angle_diff_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.abs((a - b + np.pi / 2) % np.pi - np.pi / 2))


@pytest.fixture(scope="module")
def plastic_sphere() -> tuple[Camera, dict]:
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=RADIUS)
    cam = _sphere_camera()
    out = render_visible(
        mesh, [cam], "plastic", spp=64, light_dir=LIGHT_DIR, exposure=1.0, progress=False
    )
    return cam, out


def test_output_shapes_and_polarizer_law(plastic_sphere: tuple[Camera, dict]) -> None:
    cam, out = plastic_sphere
    N, H, W = 1, cam.height, cam.width
    assert out["images"].shape == (N, H, W, 4) and out["images"].dtype == np.float32
    assert out["stokes"].shape == (N, H, W, 3) and out["masks"].shape == (N, H, W)
    s, img = out["stokes"].astype(np.float64), out["images"].astype(np.float64)
    for k, a in enumerate(np.deg2rad([0, 45, 90, 135])):
        law = 0.5 * (s[..., 0] + s[..., 1] * np.cos(2 * a) + s[..., 2] * np.sin(2 * a))
        np.testing.assert_allclose(img[..., k], law, rtol=1e-5, atol=1e-7)
    assert np.all(s[..., 0] >= np.hypot(s[..., 1], s[..., 2]) - 1e-6)  # physical Stokes


def test_masks_match_the_analytic_sphere(plastic_sphere: tuple[Camera, dict]) -> None:
    cam, out = plastic_sphere
    hit, _, _ = _sphere_hits(cam)
    assert (out["masks"][0] == hit).mean() > 0.99
    from scipy.ndimage import binary_dilation

    # Away from the silhouette (whose pixels are partly covered) the camera sees the
    # uniform ambient sky of the "window" light, radiance 0.15 in white.
    background = ~binary_dilation(out["masks"][0], iterations=2)
    s0 = out["stokes"][0, ..., 0]
    assert np.mean(s0[background]) == pytest.approx(0.15, rel=0.01)
    np.testing.assert_allclose(s0[background], 0.15, rtol=0.15)  # spectral noise at spp/8
    np.testing.assert_allclose(out["stokes"][0, ..., 1:][background], 0.0, atol=1e-4)


def test_plastic_sphere_diffuse_aolp_is_phi_and_highlight_is_phi_plus_half_pi(
    plastic_sphere: tuple[Camera, dict],
) -> None:
    cam, out = plastic_sphere
    hit, n, d = _sphere_hits(cam)
    n_cam = n @ cam.R.T
    phi = np.arctan2(n_cam[..., 1], n_cam[..., 0]) % np.pi
    theta = np.arccos(np.clip(-(n * d).sum(-1), -1, 1))
    a, s = aolp(out["stokes"][0]), out["stokes"][0]

    # Mirror point of the window centre seen from the camera (fixed-point iteration).
    L = 4 * np.sqrt(3) * RADIUS * LIGHT_DIR  # the window sits at 4 bounding radii
    C = cam.center
    n_h = L / np.linalg.norm(L) + C / np.linalg.norm(C)
    for _ in range(50):
        p = RADIUS * n_h / np.linalg.norm(n_h)
        n_h = (L - p) / np.linalg.norm(L - p) + (C - p) / np.linalg.norm(C - p)
    n_h /= np.linalg.norm(n_h)

    highlight = hit & (n @ n_h > np.cos(np.deg2rad(5.0)))
    assert highlight.sum() >= 8
    err_h = _angle_diff_deg(a[highlight], phi[highlight] + np.pi / 2)
    assert np.median(err_h) < 4.0 and err_h.max() < 12.0, err_h
    assert s[highlight, 0].mean() > 2 * s[hit, 0].mean()  # it is the highlight

    lit_diffuse = (
        hit
        & (n @ LIGHT_DIR > 0.5)
        & (n @ n_h < np.cos(np.deg2rad(30.0)))
        & (theta > np.deg2rad(30.0))
        & (theta < np.deg2rad(80.0))
    )
    assert lit_diffuse.sum() >= 200
    err_d = _angle_diff_deg(a[lit_diffuse], phi[lit_diffuse])
    assert np.median(err_d) < 3.0 and np.percentile(err_d, 90) < 8.0
    assert np.median(dolp(s)[lit_diffuse]) < 0.1  # diffuse polarisation is weak
    assert np.median(dolp(s)[highlight]) > 2 * np.median(dolp(s)[lit_diffuse])


def test_object_window_matches_a_full_frame_render(plastic_sphere: tuple[Camera, dict]) -> None:
    """The object is rendered in a crop window at full spp and the rest at spp/8: the
    object must look as in a plain full-frame render, up to the path-tracing noise."""
    cam, out = plastic_sphere
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=RADIUS)
    kw = {"spp": 64, "light_dir": LIGHT_DIR, "progress": False, "seed": 7}
    full = render_visible(mesh, [cam], "plastic", background_spp=64, exposure=1.0, **kw)
    m = out["masks"][0]
    a, b = out["stokes"][0][m], full["stokes"][0][m]
    assert np.corrcoef(a[:, 0], b[:, 0])[0, 1] > 0.9
    assert np.mean(a[:, 0]) == pytest.approx(np.mean(b[:, 0]), rel=0.02)
    assert np.median(_angle_diff_deg(aolp(a), aolp(b))) < 5.0


@pytest.mark.parametrize("material", ["glass", "conductor", "ceramic"])
def test_other_materials_render_physical_stokes(material: str) -> None:
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=RADIUS)
    cam = _sphere_camera(32, 24)
    out = render_visible(mesh, [cam], material, spp=8, env="gradient", progress=False, seed=3)
    s = out["stokes"][0].astype(np.float64)
    assert np.all(np.isfinite(s)) and s[..., 0].max() > 0
    assert np.all(s[..., 0] >= np.hypot(s[..., 1], s[..., 2]) - 1e-6)
    assert out["masks"][0].sum() > 100
    bright = out["images"].max(-1)[out["masks"]]  # auto exposure: 1 % of the object at > 0.9
    assert np.mean(bright > 0.9) == pytest.approx(0.01, abs=0.006)


def test_glass_shows_the_checker_floor_through_it() -> None:
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=RADIUS)
    cam = _sphere_camera(32, 24)
    kw = {"spp": 8, "env": "constant", "exposure": 1.0, "progress": False}
    with_floor = render_visible(mesh, [cam], "glass", floor=True, **kw)
    without = render_visible(mesh, [cam], "glass", floor=False, **kw)
    m = with_floor["masks"][0]
    s_floor, s_none = with_floor["stokes"][0, ..., 0][m], without["stokes"][0, ..., 0][m]
    # Under a uniform sky a clear sphere looks almost uniform; the checkers break that up.
    assert np.std(s_floor) > 3 * np.std(s_none)


def test_gradient_sky_is_bright_towards_world_up() -> None:
    mesh = trimesh.creation.icosphere(subdivisions=1, radius=0.01)
    K = np.array([[8.0, 0, 7.5], [0, 8.0, 5.5], [0, 0, 1]])  # 90° field of view
    cams = []
    for z in (1.0, -1.0):  # look at the zenith, then at the nadir, from beside the object
        R, t = look_at([1.0, 0, 0], [1.0, 0, z], up=(0, 1, 0))
        cams.append(Camera(K=K, R=R, t=t, width=16, height=12))
    out = render_visible(
        mesh, cams, env="gradient", spp=16, exposure=1.0, progress=False, light_dir=(0, 0, -1)
    )
    s0 = out["stokes"][..., 0]
    # sky radiance 0.05 + 0.95 sin(elevation): about 0.8 on average over the upward
    # 90° cone, 0.05 everywhere below the horizon.
    assert 0.6 < s0[0].mean() < 1.0
    np.testing.assert_allclose(s0[1], 0.05, rtol=0.1)


def test_same_seed_same_images() -> None:
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=RADIUS)
    cam = _sphere_camera(24, 18)
    a, b, c = (
        render_visible(mesh, [cam], spp=4, seed=s, progress=False)["images"] for s in (5, 5, 6)
    )
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_visible_cameras_rigid_offset() -> None:
    K = np.array([[1250.0, 0, 159.5], [0, 1250.0, 127.5], [0, 0, 1]])
    R, t = look_at([0.3, -1.2, 0.4], [0, 0, 0])
    th = Camera(K=K, R=R, t=t, width=320, height=256)
    ang = np.deg2rad(3.0)
    R_s = np.array([[np.cos(ang), 0, np.sin(ang)], [0, 1, 0], [-np.sin(ang), 0, np.cos(ang)]])
    t_s = np.array([-0.05, 0.01, 0.002])
    (vis,) = visible_cameras([th], R_s, t_s)
    X = np.random.default_rng(0).normal(size=(10, 3)) * 0.1
    np.testing.assert_allclose(X @ vis.R.T + vis.t, (X @ th.R.T + th.t) @ R_s.T + t_s, atol=1e-12)
    assert (vis.width, vis.height) == (612, 512) and vis.K[0, 0] == pytest.approx(VISIBLE_F_PX)
    (default,) = visible_cameras([th])
    assert np.linalg.norm(default.center - th.center) == pytest.approx(0.05)
    np.testing.assert_allclose(default.R, th.R)


def test_bad_input_is_named() -> None:
    mesh = trimesh.creation.icosphere(subdivisions=1, radius=RADIUS)
    cam = _sphere_camera(16, 12)
    with pytest.raises(InputError, match="material"):
        render_visible(mesh, [cam], "wood", progress=False)
    with pytest.raises(InputError, match="env"):
        render_visible(mesh, [cam], env="studio", progress=False)
    with pytest.raises(InputError, match="spp"):
        render_visible(mesh, [cam], spp=0, progress=False)
    with pytest.raises(InputError, match="cameras"):
        render_visible(mesh, [], progress=False)
    with pytest.raises(InputError, match="stereo_R"):
        visible_cameras([cam], stereo_R=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(InputError, match="light_dir"):
        render_visible(mesh, [cam], light_dir=(0, 0, 0), progress=False)
