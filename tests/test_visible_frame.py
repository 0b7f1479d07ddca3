"""OpenCV → Mitsuba camera and Mitsuba → SPEC §1 Stokes frame (tpmvs.simulate.mitsuba_frame).

Oracles: the OpenCV projection of tpmvs.geometry (rays and a rendered point),
an ideal linear polarizer turned by a known angle (Malus' law), and the Fresnel
equations for a smooth dielectric mirror under a uniform sky,
whose reflection is polarised perpendicular to the plane of incidence with
DoLP = (Rs - Rp) / (Rs + Rp).
"""

from __future__ import annotations

import numpy as np
import pytest

from tpmvs.errors import InputError
from tpmvs.geometry import Camera, look_at, pixel_grid, pixel_rays, project

mi = pytest.importorskip("mitsuba")
pytestmark = pytest.mark.mitsuba

from tpmvs.simulate import mitsuba_frame as mf  # noqa: E402


def _random_camera(rng: np.random.Generator, W: int = 40, H: int = 30) -> Camera:
    f = rng.uniform(30.0, 80.0)
    K = np.array(
        [[f, 0, W / 2 + rng.uniform(-5, 5)], [0, f, H / 2 + rng.uniform(-5, 5)], [0, 0, 1]]
    )
    eye = rng.normal(size=3) * 2.0
    R, t = look_at(eye, rng.normal(size=3) * 0.1, up=rng.normal(size=3))
    return Camera(K=K, R=R, t=t, width=W, height=H)


def _rolled(R: np.ndarray, t: np.ndarray, roll: float) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.cos(roll), np.sin(roll)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    return Rz @ R, Rz @ t


def test_sensor_rays_match_opencv_pixel_rays() -> None:
    mf.require_mitsuba()
    rng = np.random.default_rng(3)
    for _ in range(4):
        cam = _random_camera(rng)
        sensor = mi.load_dict(mf.sensor_dict(cam, spp=1))
        uv = pixel_grid(cam.width, cam.height)[::7, ::5].reshape(-1, 2)
        o_ref, d_ref = pixel_rays(uv, cam.K, cam.R, cam.t)
        for (u, v), o, d in zip(uv, o_ref, d_ref):
            pos = mi.Point2f((u + 0.5) / cam.width, (v + 0.5) / cam.height)
            ray, _ = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
            # Mitsuba starts the ray on its near plane (1e-4 in front): on the same line.
            off = np.array(ray.o) - o
            assert np.linalg.norm(off) < 1e-3
            np.testing.assert_allclose(np.cross(off, d), 0.0, atol=1e-6)
            np.testing.assert_allclose(np.array(ray.d), d, atol=1e-5)


@pytest.mark.parametrize("crop", [None, (20, 5, 15, 20)])
def test_rendered_point_lands_on_its_opencv_pixel(crop: tuple[int, ...] | None) -> None:
    mf.require_mitsuba()
    K = np.array([[70.0, 0, 27.3], [0, 70.0, 14.8], [0, 0, 1]])  # off-centre principal point
    R, t = _rolled(*look_at([0.4, -2.0, 0.7], [0, 0, 0]), 0.4)
    cam = Camera(K=K, R=R, t=t, width=48, height=32)
    X = np.array([0.12, 0.05, -0.08])
    scene = mi.load_dict(
        {
            "type": "scene",
            "integrator": {"type": "stokes", "nested": {"type": "path", "max_depth": 2}},
            "sensor": mf.sensor_dict(cam, spp=64, crop=crop),
            "dot": {
                "type": "sphere",
                "center": X.tolist(),
                "radius": 0.08,
                "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [1.0] * 3}},
            },
        }
    )
    mi.render(scene, spp=64, seed=1)
    s0 = np.asarray(dict(scene.sensors()[0].film().bitmap().split())["S0"])[..., 1]
    assert s0.max() > 0.5
    uv = pixel_grid(cam.width, cam.height)
    if crop is not None:  # the film holds only the window (u0, v0, w, h)
        uv = uv[crop[1] : crop[1] + crop[3], crop[0] : crop[0] + crop[2]]
    centroid = (uv * s0[..., None]).sum((0, 1)) / s0.sum()
    uv_ref, depth = project(X, K, R, t)
    assert depth > 0
    np.testing.assert_allclose(centroid, uv_ref, atol=0.1)


def _fresnel_dolp(cos_i: np.ndarray, eta: float) -> np.ndarray:
    sin_t = np.sqrt(1 - cos_i**2) / eta
    cos_t = np.sqrt(1 - sin_t**2)
    rs = ((cos_i - eta * cos_t) / (cos_i + eta * cos_t)) ** 2
    rp = ((eta * cos_i - cos_t) / (eta * cos_i + cos_t)) ** 2
    return (rs - rp) / (rs + rp)


def _spec_frame_angle(e_cam: np.ndarray, d_cam: np.ndarray) -> np.ndarray:
    """Angle of the field direction e in the SPEC frame of the rays d (camera frame)."""
    x_s = np.array([1.0, 0, 0]) - d_cam[..., :1] * d_cam
    x_s /= np.linalg.norm(x_s, axis=-1, keepdims=True)
    y_s = np.cross(d_cam, x_s)
    return np.arctan2((e_cam * y_s).sum(-1), (e_cam * x_s).sum(-1)) % np.pi


def _angle_diff_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.abs((a - b + np.pi / 2) % np.pi - np.pi / 2))


@pytest.mark.parametrize("roll_deg", [0.0, 35.0, 70.0, 120.0, 160.0])
def test_stokes_frame_dielectric_mirror(roll_deg: float) -> None:
    """The reflection of a uniform sky in a smooth η=1.5 plane (z = 0) is s-polarised."""
    from tpmvs.polarimetry import aolp, dolp

    mf.require_mitsuba()
    W, H, eta = 40, 30, 1.5
    inc = np.deg2rad(55.0)
    eye = 3.0 * np.array([np.sin(inc) * 0.6, -np.sin(inc) * 0.8, np.cos(inc)])
    R, t = _rolled(*look_at(eye, [0, 0, 0]), np.deg2rad(roll_deg))
    # A wide (67°) field of view, so that the off-axis part of the frame change matters.
    K = np.array([[30.0, 0, 19.5], [0, 30.0, 14.5], [0, 0, 1]])
    cam = Camera(K=K, R=R, t=t, width=W, height=H)
    scene = mi.load_dict(
        {
            "type": "scene",
            "integrator": {"type": "stokes", "nested": {"type": "path", "max_depth": 2}},
            "sensor": mf.sensor_dict(cam, spp=32),
            "sky": {"type": "constant", "radiance": {"type": "rgb", "value": [1.0] * 3}},
            "mirror": {
                "type": "rectangle",
                "to_world": mi.ScalarTransform4f().scale([50.0, 50.0, 1.0]),
                "bsdf": {
                    "type": "pplastic",
                    "diffuse_reflectance": {"type": "rgb", "value": [0.0] * 3},
                    "alpha": 0.005,
                    "int_ior": eta,
                    "ext_ior": 1.0,
                },
            },
        }
    )
    mi.render(scene, spp=32, seed=2)
    layers = dict(scene.sensors()[0].film().bitmap().split())
    s_mi = np.stack([np.asarray(layers[f"S{k}"])[..., 1] for k in range(3)], -1)
    s = mf.mitsuba_to_spec_stokes(s_mi, cam)

    o, d_w = pixel_rays(pixel_grid(W, H), cam.K, cam.R, cam.t)
    depth = -o[..., 2] / d_w[..., 2]
    hit_xy = o[..., :2] + depth[..., None] * d_w[..., :2]
    on_mirror = (depth > 0) & (np.abs(hit_xy) < 50).all(-1)
    assert on_mirror.mean() > 0.9
    n = np.array([0.0, 0.0, 1.0])
    e_w = np.cross(n, d_w)  # s direction: perpendicular to the plane of incidence
    expected = _spec_frame_angle(e_w @ R.T, d_w @ R.T)
    err = _angle_diff_deg(aolp(s), expected)[on_mirror]
    assert np.percentile(err, 99) < 1.0, err.max()  # a plain s2 flip would be 12° off
    cos_i = np.abs(d_w[..., 2])
    ok = on_mirror & (cos_i > np.cos(np.deg2rad(80.0)))
    np.testing.assert_allclose(dolp(s)[ok], _fresnel_dolp(cos_i[ok], eta), atol=0.03)

    # Central pixel, against the plain image-plane angle atan2(e_y, e_x) of SPEC §1.
    e_c = R @ np.cross(n, R.T @ np.array([0.0, 0.0, 1.0]))
    centre = aolp(s)[H // 2 - 1 : H // 2 + 1, W // 2 - 1 : W // 2 + 1]
    assert _angle_diff_deg(centre, np.arctan2(e_c[1], e_c[0]) % np.pi).max() < 2.0


@pytest.mark.parametrize("beta_deg", [0.0, 30.0, 75.0, 120.0, 165.0])
def test_stokes_frame_linear_polarizer(beta_deg: float) -> None:
    """A sheet polarizer across the view, its transmission axis (the sheet's local x)
    turned by β from +u towards +v: the light behind it has AoLP = β, DoLP = 1 and
    half the sky's radiance (Malus). Checked near the axis only: Mitsuba's polarizer
    is a normal-incidence element."""
    from tpmvs.polarimetry import aolp, dolp

    mf.require_mitsuba()
    K = np.array([[40.0, 0, 15.5], [0, 40.0, 11.5], [0, 0, 1]])
    cam = Camera(K=K, R=np.eye(3), t=np.zeros(3), width=32, height=24)  # world = camera
    sheet = mi.ScalarTransform4f().translate([0, 0, 1.0]).rotate([0, 0, 1], beta_deg)
    scene = mi.load_dict(
        {
            "type": "scene",
            "integrator": {"type": "stokes", "nested": {"type": "path", "max_depth": 3}},
            "sensor": mf.sensor_dict(cam, spp=4),
            "sky": {"type": "constant", "radiance": {"type": "rgb", "value": [1.0] * 3}},
            "sheet": {
                "type": "rectangle",
                "to_world": sheet.scale([5.0, 5.0, 1.0]),
                "bsdf": {"type": "polarizer"},
            },
        }
    )
    mi.render(scene, spp=4, seed=0)
    layers = dict(scene.sensors()[0].film().bitmap().split())
    s_mi = np.stack([np.asarray(layers[f"S{k}"])[..., 1] for k in range(3)], -1)
    s = mf.mitsuba_to_spec_stokes(s_mi, cam)[10:14, 14:18]  # rays within 3° of the axis
    assert _angle_diff_deg(aolp(s), np.deg2rad(beta_deg)).max() < 0.5
    np.testing.assert_allclose(dolp(s), 1.0, atol=1e-3)
    np.testing.assert_allclose(s[..., 0], 0.5, rtol=0.05)


def test_off_axis_frame_correction_is_a_rotation() -> None:
    K = np.array([[50.0, 0, 19.5], [0, 50.0, 14.5], [0, 0, 1]])
    cam = Camera(K=K, R=np.eye(3), t=np.zeros(3), width=40, height=30)
    rng = np.random.default_rng(0)
    s = rng.normal(size=(30, 40, 3))
    s[..., 0] = np.abs(s[..., 0]) + 3
    out = mf.mitsuba_to_spec_stokes(s, cam)
    np.testing.assert_allclose(out[..., 0], s[..., 0], rtol=1e-6)
    np.testing.assert_allclose(
        np.hypot(out[..., 1], out[..., 2]), np.hypot(s[..., 1], s[..., 2]), rtol=1e-5
    )
    # Next to the optical axis (the principal point is between pixels) s2 just flips.
    np.testing.assert_allclose(out[14:16, 19:21, 2], -s[14:16, 19:21, 2], atol=1e-3)


def test_non_square_pixels_are_refused() -> None:
    K = np.array([[50.0, 0, 20], [0, 51.0, 15], [0, 0, 1]])
    cam = Camera(K=K, R=np.eye(3), t=np.zeros(3), width=40, height=30)
    with pytest.raises(InputError, match="square pixels"):
        mf.check_square_pixels(cam)


def test_missing_mitsuba_names_the_package(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    from tpmvs.errors import TpmvsError

    monkeypatch.setitem(sys.modules, "mitsuba", None)
    with pytest.raises(TpmvsError, match="pip install mitsuba"):
        mf.require_mitsuba()
