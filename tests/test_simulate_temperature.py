"""Non-uniform object temperature and the per-vertex ground truth (gt/vertex_*.npy).

Oracles: the closed forms of the fields (end points, the exponential law of a heated
fin, the raised cosine of a hot spot), Kirchhoff emission of the analytic sphere at
the local temperature, and the mirror geometry of a corner for self-reflection.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from tpmvs import physics
from tpmvs.data import load_scene
from tpmvs.data.meshes import read_mesh
from tpmvs.errors import InputError
from tpmvs.geometry import pixel_grid, pixel_rays
from tpmvs.simulate import Sensor, SimConfig, load_object, simulate_scene
from tpmvs.simulate.config import ALUMINIUM_ETA
from tpmvs.simulate.raycast import MeshCaster
from tpmvs.simulate.temperature import TemperatureField
from tpmvs.simulate.thermal import _incident_excess

SMALL = Sensor(width=48, height=40, pitch_um=80.0)
BASE = SimConfig(n_views=2, sensor=SMALL, netd_K=0.0)
SIZE = 0.15


@pytest.fixture(scope="module")
def sphere():
    return load_object("sphere", size_m=SIZE)


def test_linear_gradient_closed_form():
    f = TemperatureField("gradient", t_bottom_K=330.0, t_top_K=290.0, z_bottom_m=0.0, z_top_m=0.2)
    z = np.array([-0.1, 0.0, 0.05, 0.1, 0.2, 0.3])
    t = f.surface_temperature(np.c_[0 * z, 0 * z, z], BASE)
    np.testing.assert_allclose(t, [330, 330, 320, 310, 290, 290])


def test_heated_base_is_an_exponential_fin_between_its_end_temperatures():
    lam = 0.2
    f = TemperatureField("gradient", 340.0, 300.0, "heated_base", lam, 0.0, 1.0)
    s = np.linspace(0, 1, 21)
    t = f.surface_temperature(np.c_[0 * s, 0 * s, s], BASE)
    assert t[0] == pytest.approx(340.0) and t[-1] == pytest.approx(300.0)
    assert np.all(np.diff(t) < 0)
    # T − T_∞ = A e^(−s/λ) for the asymptote T_∞ of the infinitely long fin
    tail = np.exp(-1 / lam)
    t_inf = 300.0 - 40.0 * tail / (1 - tail)
    slope = np.polyfit(s, np.log(t - t_inf), 1)[0]
    assert slope == pytest.approx(-1 / lam, rel=1e-9)


def test_hot_spot_raised_cosine():
    cfg = dataclasses.replace(BASE, t_object_K=300.0)
    f = TemperatureField("hot_spot", center_m=(0.0, 0.0, 0.1), radius_m=0.04, t_peak_K=340.0)
    d = np.array([0.0, 0.02, 0.04, 0.1])
    t = f.surface_temperature(np.c_[d, 0 * d, 0.1 + 0 * d], cfg)
    np.testing.assert_allclose(t, [340.0, 320.0, 300.0, 300.0], atol=1e-9)


def test_bad_fields_name_the_parameter():
    with pytest.raises(InputError, match="t_top_K"):
        TemperatureField("gradient", t_bottom_K=300.0)
    with pytest.raises(InputError, match="kind"):
        TemperatureField("spiral")
    with pytest.raises(InputError, match="t_peak_K"):
        TemperatureField("hot_spot")
    with pytest.raises(InputError, match="unresolved"):
        TemperatureField("gradient", 300.0, 310.0).surface_temperature(np.zeros((1, 3)), BASE)


def test_sphere_emits_at_its_local_temperature(sphere):
    """Pure emission of a sphere with a vertical gradient: s0 = ε+(θ) B(T(z)) at each
    hit point, and the DoLP is still the emission closed form (it does not depend on T)."""
    field = TemperatureField("gradient", t_bottom_K=340.0, t_top_K=290.0)
    cfg = dataclasses.replace(
        BASE, temperature=field, reflect_env=False, reflect_self=False, sensor=Sensor(64, 52, 60.0)
    )
    scene = simulate_scene(sphere, None, cfg, progress=False)
    th = scene.thermal
    cam = th.cameras[0]
    m = th.masks[0]
    o, d = pixel_rays(pixel_grid(cam.width, cam.height)[m], cam.K, cam.R, cam.t)
    # the exact sphere through the mesh's vertices: centre and radius from the bounding box
    c, r = (
        0.5 * (sphere.bounds[0] + sphere.bounds[1]),
        0.5 * (sphere.bounds[1] - sphere.bounds[0])[0],
    )
    oc = o - c
    b = (oc * d).sum(-1)
    t_hit = -b - np.sqrt(np.maximum(b**2 - (oc * oc).sum(-1) + r**2, 0))
    x = o + t_hit[:, None] * d
    n = (x - c) / r
    theta = np.arccos(np.clip(-(n * d).sum(-1), -1, 1))
    temp = 340.0 + (290.0 - 340.0) * x[:, 2] / (sphere.bounds[1][2] - sphere.bounds[0][2])
    eps = 1 - 0.5 * (physics.fresnel_rs(theta, 1.5) + physics.fresnel_rp(theta, 1.5))
    s0 = th.stokes[0][m, 0]
    inner = theta < np.deg2rad(70)  # away from the faceted silhouette
    np.testing.assert_allclose(s0[inner], (eps * physics.band_radiance(temp))[inner], rtol=2e-3)
    dolp = np.hypot(th.stokes[0][m, 1], th.stokes[0][m, 2]) / s0
    np.testing.assert_allclose(dolp[inner], physics.emission_dolp(theta, 1.5)[inner], atol=2e-3)


def test_self_reflection_sees_the_local_temperature_of_the_hit_point():
    """A corner: floor z = 0 and a wall x = 0 facing +x (separate vertices: flat normals).
    A ray that strikes the floor at 45° towards −x mirrors up into the wall at the height
    the geometry gives, meeting it at 45°; the radiance it brings is what the wall sends
    there, ε+(45°) B(T(z)) + R+(45°) B(T_env), with T(z) the local temperature."""
    v = np.array(
        [
            [0, -1, 0],
            [1, -1, 0],
            [1, 1, 0],
            [0, 1, 0],
            [0, -1, 0],
            [0, 1, 0],
            [0, 1, 1],
            [0, -1, 1],
        ],
        float,
    )
    f = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    mesh = trimesh.Trimesh(v, f, process=False)
    assert np.allclose(mesh.face_normals[:2], [0, 0, 1])
    assert np.allclose(mesh.face_normals[2:], [1, 0, 0])
    field = TemperatureField("gradient", 350.0, 300.0, z_bottom_m=0.0, z_top_m=1.0)
    cfg = dataclasses.replace(BASE, temperature=field)
    xs = np.array([0.2, 0.5, 0.7])
    points = np.c_[xs, 0 * xs, 0 * xs]
    dirs = np.tile([-1.0, 0.0, -1.0], (3, 1)) / np.sqrt(2)
    normals = np.tile([0.0, 0.0, 1.0], (3, 1))
    excess = _incident_excess(MeshCaster(mesh), points, normals, normals, dirs, cfg)
    z_wall = xs  # the mirror ray (−1, 0, 1)/√2 from (x, 0, 0) meets x = 0 at z = x
    # η 1.5 at 45°, textbook Fresnel: R_s = 0.092013, R_p = 0.008466
    r_plus = 0.5 * (0.092013 + 0.008466)
    env = physics.band_radiance(cfg.t_env_K)
    expected = (1 - r_plus) * physics.band_radiance(350.0 - 50.0 * z_wall) + r_plus * env - env
    # (the simulator lifts mirror-ray origins 1e-5 of the scene size off the surface)
    np.testing.assert_allclose(excess, expected, rtol=1e-4)
    # a metal wall mirrors the room: almost nothing comes back above the environment
    metal = dataclasses.replace(cfg, eta=ALUMINIUM_ETA)
    back = _incident_excess(MeshCaster(mesh), points, normals, normals, dirs, metal)
    assert np.all(back < 0.02 * expected)


def test_ground_truth_files_follow_the_vertices_of_gt_mesh(tmp_path):
    mesh = load_object("tumbler", size_m=SIZE)
    field = TemperatureField("hot_spot", t_peak_K=340.0)
    cfg = dataclasses.replace(BASE, temperature=field, eta=(1.5, ALUMINIUM_ETA))
    simulate_scene(mesh, tmp_path / "s", cfg, progress=False)
    scene = load_scene(tmp_path / "s")
    gt_mesh = read_mesh(scene.gt.mesh_path, process=False)
    t, eta = scene.gt.vertex_temperature_K, scene.gt.vertex_eta
    assert t.shape == eta.shape == (len(gt_mesh.vertices),)
    assert t.dtype == np.float64 and eta.dtype == np.complex128
    # the resolved field, recorded in scene.json, gives the stored values at the vertices
    rec = scene.meta["simulation"]["temperature"]
    center, radius = np.asarray(rec["center_m"]), rec["radius_m"]
    dist = np.linalg.norm(np.asarray(gt_mesh.vertices) - center, axis=1)
    bump = np.where(dist < radius, 0.5 * (1 + np.cos(np.pi * dist / radius)), 0)
    np.testing.assert_allclose(t, cfg.t_object_K + (340.0 - cfg.t_object_K) * bump, atol=1e-4)
    assert t.max() == pytest.approx(340.0, abs=0.5)
    # body (part 0) dielectric, lid (part 1) aluminium
    parts = np.asarray(mesh.face_attributes["part"])
    lid_vertices = np.unique(mesh.faces[parts == 1])
    assert np.all(eta[lid_vertices] == ALUMINIUM_ETA)
    assert np.all(np.delete(eta, lid_vertices) == 1.5)
    assert scene.meta["simulation"]["eta"] == [1.5, {"n": 31.3, "k": 104.1}]


def test_uniform_scene_writes_ground_truth_too(tmp_path, sphere):
    simulate_scene(sphere, tmp_path / "u", BASE, progress=False)
    scene = load_scene(tmp_path / "u")
    n = len(read_mesh(scene.gt.mesh_path, process=False).vertices)
    np.testing.assert_array_equal(scene.gt.vertex_temperature_K, np.full(n, BASE.t_object_K))
    np.testing.assert_array_equal(scene.gt.vertex_eta, np.full(n, 1.5))
    assert scene.gt.vertex_eta.dtype == np.float64


def test_reader_names_a_bad_vertex_file(tmp_path, sphere):
    from tpmvs.errors import SceneError

    simulate_scene(sphere, tmp_path / "b", BASE, progress=False)
    np.save(tmp_path / "b" / "gt" / "vertex_temperature_K.npy", np.zeros(7))
    with pytest.raises(SceneError, match=r"vertex_temperature_K\.npy"):
        load_scene(tmp_path / "b")


def test_render_thermal_resolves_the_field_against_its_mesh(sphere):
    from tpmvs.simulate import thermal_cameras
    from tpmvs.simulate.scene import render_thermal

    field = TemperatureField("gradient", t_bottom_K=300.0, t_top_K=300.0)
    cfg = dataclasses.replace(BASE, temperature=field)
    cams = thermal_cameras(sphere, cfg)
    a = render_thermal(sphere, cams, cfg, progress=False)["stokes"]
    b = render_thermal(sphere, cams, dataclasses.replace(BASE, t_object_K=300.0), False)["stokes"]
    np.testing.assert_allclose(a, b, rtol=1e-6)  # a flat gradient is a uniform object
