"""3D thermography: inverse band radiance, the joint (T, η) estimator, radiometry,
outputs. Oracles: SciPy root finding, the forward model of tpmvs.physics (the
simulator's), closed forms, and an independent PLY parser."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.optimize import brentq

from tpmvs.data.types import Modality
from tpmvs.errors import InputError, SceneError
from tpmvs.geometry import Camera
from tpmvs.physics import (
    band_radiance,
    band_temperature,
    fresnel_rp,
    fresnel_rs,
    opaque_body_stokes,
    rotate_stokes,
)
from tpmvs.thermography import (
    Observations,
    ThermographyConfig,
    estimate_temperature_eta,
    naive_temperature,
    scene_radiometry,
)
from tpmvs.thermography.outputs import ply_bytes
from tpmvs.thermography.radiometry import environment_radiance, radiance_stokes

T_OBJ, T_ENV, ETA = 318.15, 296.15, 1.5


@pytest.mark.parametrize("T", [60.0, 250.0, 296.15, 318.15, 500.0, 1200.0])
@pytest.mark.parametrize("band", [(8e-6, 14e-6), (3e-6, 5e-6)])
def test_band_temperature_matches_scipy_root(T, band):
    L = float(band_radiance(T, *band))
    ref = brentq(lambda t: float(band_radiance(t, *band)) - L, 20.0, 5000.0, xtol=1e-12)
    assert float(band_temperature(L, *band)) == pytest.approx(ref, abs=1e-8)


def test_band_temperature_vectorised_and_torch():
    torch = pytest.importorskip("torch")
    T = np.linspace(250, 400, 7)
    L = band_radiance(T)
    assert np.allclose(band_temperature(L), T, atol=1e-9)
    Tt = band_temperature(torch.as_tensor(L))
    assert isinstance(Tt, torch.Tensor) and np.allclose(Tt.numpy(), T, atol=1e-9)
    with pytest.raises(InputError):
        band_temperature(np.array([1.0, -2.0]))


def _sphere_observations(T_v, eta_v, n_views=12, seed=0):
    """Observations of an icosphere's vertices from a ring of cameras, made with
    opaque_body_stokes (the simulator's model) and rotated into the image frame."""
    rng = np.random.default_rng(seed)
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    V = len(mesh.vertices)
    n = mesh.vertex_normals
    az = np.linspace(0, 2 * np.pi, n_views, endpoint=False)
    centers = np.stack([0.5 * np.cos(az), 0.5 * np.sin(az), 0.15 * np.ones_like(az)], 1)
    to_cam = centers[None] - mesh.vertices[:, None]
    to_cam /= np.linalg.norm(to_cam, axis=-1, keepdims=True)
    cos = (to_cam * n[:, None]).sum(-1)
    vi, ci = np.nonzero(cos > np.cos(np.deg2rad(84)))
    theta = np.arccos(cos[vi, ci])
    phi = rng.uniform(0, np.pi, len(vi))
    s = opaque_body_stokes(theta, eta_v[vi], T_v[vi], T_ENV)
    s = np.asarray(rotate_stokes(s, phi))
    obs = Observations(vi, ci, theta, phi, s, np.full(len(vi), -1), V, n_views)
    return mesh, obs


def test_sphere_noiseless_recovers_T_and_eta():
    """A sphere of known T and η, noiseless: both recovered to 1e-3 at every vertex."""
    mesh, obs = _sphere_observations(np.full(642, T_OBJ), np.full(642, ETA))
    cfg = ThermographyConfig(normal_std_deg=0.0, smooth_eta=None, smooth_T_K=None)
    res = estimate_temperature_eta(obs, mesh.faces, float(band_radiance(T_ENV)), 0.03, 0.045, cfg)
    seen = res.n_views > 0
    assert seen.mean() > 0.8
    assert np.abs(res.temperature_K[seen] - T_OBJ).max() < 1e-3
    assert np.abs(res.eta[seen] - ETA).max() < 1e-3
    assert np.all(res.temperature_std_K[seen] > 0) and np.all(res.eta_std[seen] > 0)
    # the constant-emissivity answer under-reads, most at grazing views
    assert np.nanmean(res.temperature_naive_K[seen]) < T_OBJ - 0.3
    assert np.nanmean(res.temperature_naive_grazing_K) < np.nanmean(res.temperature_naive_K)


def test_sphere_two_parts_with_smoothness_prior():
    """Per-vertex truth that varies (two η halves, a temperature gradient) is followed
    exactly without a prior; with noise the η prior lowers the η error."""
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    z = mesh.vertices[:, 2]
    T_v = T_OBJ + 40 * z  # 4 K over the sphere
    eta_v = np.where(z > 0, 1.8, 1.5)
    mesh, obs = _sphere_observations(T_v, eta_v)
    E = float(band_radiance(T_ENV))
    free = estimate_temperature_eta(
        obs,
        mesh.faces,
        E,
        0.03,
        0.045,
        ThermographyConfig(normal_std_deg=0.0, smooth_eta=None, smooth_T_K=None),
    )
    seen = free.n_views > 0
    assert np.abs(free.temperature_K - T_v)[seen].max() < 1e-3
    assert np.abs(free.eta - eta_v)[seen].max() < 1e-3
    # with noise, the smoothness prior on η pays off on a uniform-η region
    mesh, obs = _sphere_observations(np.full(642, T_OBJ), np.full(642, ETA))
    rng = np.random.default_rng(1)
    obs.stokes[:, 0] += rng.normal(0, 0.03, len(obs))
    obs.stokes[:, 1:] += rng.normal(0, 0.045, (len(obs), 2))
    errs = {}
    for prior in (None, 0.01):
        cfg = ThermographyConfig(normal_std_deg=0.0, smooth_eta=prior)
        r = estimate_temperature_eta(obs, mesh.faces, E, 0.03, 0.045, cfg)
        errs[prior] = np.nanmean(np.abs(r.eta - ETA))
        # the reported uncertainty is of the size of the error
        assert 0.3 < np.nanmedian(np.abs(r.temperature_K - T_OBJ) / r.temperature_std_K) < 1.5
    assert errs[0.01] < 0.5 * errs[None]


def test_self_reflection_term_is_modelled():
    """Observations that see the object itself in the mirror direction: with the term
    modelled the answer is exact, without it the temperature is off."""
    mesh, obs = _sphere_observations(np.full(642, T_OBJ), np.full(642, ETA))
    hit = np.arange(len(obs)) % 3 == 0
    seen_v = np.unique(obs.vertex)
    obs.self_hit[hit] = seen_v[(np.searchsorted(seen_v, obs.vertex[hit]) + 7) % len(seen_v)]
    obs.self_hit_theta[hit] = np.deg2rad(50.0)
    L, E = float(band_radiance(T_OBJ)), float(band_radiance(T_ENV))
    # the hit point sends ε₊(50°) L + R₊(50°) E back: an excess ε₊ (L − E) over E
    sent = 1 - 0.5 * (fresnel_rs(np.deg2rad(50.0), ETA) + fresnel_rp(np.deg2rad(50.0), ETA))
    rs, rp = fresnel_rs(obs.theta[hit], ETA), fresnel_rp(obs.theta[hit], ETA)
    X = sent * (L - E)
    extra = np.stack([0.5 * (rs + rp) * X, 0.5 * (rp - rs) * X], -1)
    c, s = np.cos(2 * obs.phi[hit]), np.sin(2 * obs.phi[hit])
    obs.stokes[hit, 0] += extra[:, 0]
    obs.stokes[hit, 1] += c * extra[:, 1]
    obs.stokes[hit, 2] += s * extra[:, 1]
    cfg = ThermographyConfig(normal_std_deg=0.0, smooth_eta=None, smooth_T_K=None)
    res = estimate_temperature_eta(obs, mesh.faces, E, 0.03, 0.045, cfg)
    seen = res.n_views > 0
    assert np.abs(res.temperature_K[seen] - T_OBJ).max() < 1e-3
    off = estimate_temperature_eta(
        obs,
        mesh.faces,
        E,
        0.03,
        0.045,
        ThermographyConfig(
            normal_std_deg=0.0, smooth_eta=None, smooth_T_K=None, self_reflection=False
        ),
    )
    assert np.abs(off.temperature_K[seen] - T_OBJ).mean() > 0.05


def test_naive_temperature_closed_form():
    """At normal incidence with the true emissivity the naive answer is exact."""
    eps = 1 - ((ETA - 1) / (ETA + 1)) ** 2
    s0 = float(opaque_body_stokes(0.0, ETA, T_OBJ, T_ENV)[0])
    T = naive_temperature(np.array([s0]), float(band_radiance(T_ENV)), eps, (8e-6, 14e-6))
    assert T[0] == pytest.approx(T_OBJ, abs=1e-9)


def _modality(meta, stokes):
    cam = Camera(
        np.array([[50.0, 0, 7.5], [0, 50.0, 5.5], [0, 0, 1]]), np.eye(3), np.zeros(3), 16, 12
    )
    masks = np.zeros((1, 12, 16), bool)
    masks[0, 4:8, 5:11] = True
    return Modality(
        "thermal",
        [cam],
        np.eye(4),
        masks,
        stokes=stokes,
        angles_rad=np.deg2rad([0.0, 45.0, 90.0, 135.0]),
        meta=meta,
    )


def test_radiometry_map_and_environment():
    s = np.zeros((1, 12, 16, 3), np.float32)
    s[..., 0] = 100.0
    s[..., 1] = 4.0
    m = _modality(
        {
            "image_units": "counts",
            "radiometry": {"gain": 0.5, "offset": 3.0, "band_um": [7.5, 13.5]},
        },
        s,
    )
    rad = scene_radiometry(m)
    assert rad.absolute and rad.band_m == pytest.approx((7.5e-6, 13.5e-6))
    out = radiance_stokes(m, rad)
    # I = ½(s0 + …) per polarizer image: an offset o on every image adds 2o to s0 only
    assert out[0, 0, 0] == pytest.approx([0.5 * 100 + 2 * 3.0, 0.5 * 4.0, 0.0])
    assert environment_radiance(out[..., 0], m.masks, margin=1) == pytest.approx(56.0)
    sim = scene_radiometry(_modality({"image_units": "W m^-2 sr^-1 (3-5 um band radiance)"}, s))
    assert sim.absolute and sim.band_m == pytest.approx((3e-6, 5e-6))
    assert not scene_radiometry(_modality({"image_units": "counts"}, s)).absolute
    with pytest.raises(SceneError, match="radiometry"):
        scene_radiometry(_modality({"radiometry": {"gain": -1}}, s))


def _parse_ply(data: bytes) -> dict[str, np.ndarray]:
    """Minimal reader of a binary little-endian PLY's vertex element (no plyfile)."""
    head, body = data.split(b"end_header\n", 1)
    lines = head.decode().splitlines()
    n_v = next(int(x.split()[2]) for x in lines if x.startswith("element vertex"))
    types = {"float": "<f4", "int": "<i4", "uchar": "u1"}
    props, in_vertex = [], False
    for x in lines:
        if x.startswith("element"):
            in_vertex = x.startswith("element vertex")
        elif x.startswith("property") and in_vertex:
            _, t, name = x.split()
            props.append((name, types[t]))
    arr = np.frombuffer(body, np.dtype(props), n_v)
    return {name: arr[name] for name, _ in props}


def test_ply_properties_read_back_by_trimesh_and_a_plain_parser(tmp_path):
    mesh = trimesh.creation.icosphere(subdivisions=1)
    V = len(mesh.vertices)
    T = np.linspace(300, 320, V).astype(np.float32)
    T[0] = np.nan
    nv = np.arange(V, dtype=np.int32)
    data = ply_bytes(
        mesh.vertices,
        mesh.faces,
        {"temperature_K": T, "n_views": nv},
        {"temperature_K": "f4", "n_views": "i4"},
    )
    (tmp_path / "m.ply").write_bytes(data)
    back = trimesh.load(tmp_path / "m.ply", process=False)
    assert np.allclose(back.vertices, mesh.vertices, atol=1e-6)
    assert np.array_equal(back.faces, mesh.faces)
    raw = back.metadata["_ply_raw"]["vertex"]["data"]
    assert np.array_equal(raw["temperature_K"].ravel(), T, equal_nan=True)
    assert np.array_equal(raw["n_views"].ravel(), nv)
    plain = _parse_ply(data)
    assert np.array_equal(plain["temperature_K"], T, equal_nan=True)
    assert np.array_equal(plain["n_views"], nv)


@pytest.fixture(scope="module")
def sphere_scene(tmp_path_factory):
    from tpmvs.simulate import SimConfig, simulate_scene
    from tpmvs.simulate.config import Sensor

    root = tmp_path_factory.mktemp("th") / "sphere"
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    cfg = SimConfig(
        n_views=8,
        sensor=Sensor(width=96, height=80, focal_mm=4.5),
        netd_K=0.0,
        t_object_K=T_OBJ,
        t_env_K=T_ENV,
        eta=ETA,
    )
    simulate_scene(mesh, root, cfg)
    return root


def test_simulated_sphere_end_to_end_noiseless(sphere_scene):
    """The simulator's noiseless sphere, measured on its GT mesh through images, masks
    and cameras only: T and η to 1e-3 at every vertex seen."""
    from tpmvs.data.io import load_scene
    from tpmvs.thermography import measure

    scene = load_scene(sphere_scene, modalities=("thermal",))
    gt = trimesh.load(sphere_scene / "gt" / "mesh.ply", process=False)
    res, rad, _ = measure(gt, scene, ThermographyConfig(smooth_eta=None, smooth_T_K=None))
    seen = res.n_views > 0
    assert rad.absolute and seen.mean() > 0.9
    assert np.abs(res.temperature_K[seen] - T_OBJ).max() < 1e-3
    assert np.abs(res.eta[seen] - ETA).max() < 1e-3
    assert abs(float(band_temperature(res.env_radiance)) - T_ENV) < 1e-3


def test_cli_writes_outputs_and_refuses_bad_options(sphere_scene, tmp_path, capsys):
    from tpmvs.cli.main import main

    run = tmp_path / "run"
    run.mkdir()
    (run / "mesh.ply").write_bytes((sphere_scene / "gt" / "mesh.ply").read_bytes())
    assert main(["thermography", str(run), str(sphere_scene), "--evaluate"]) == 0
    out = capsys.readouterr().out
    assert "evaluate: mean |T error|" in out
    th = run / "thermography"
    for f in (
        "mesh.ply",
        "mesh_colored.ply",
        "temperature.png",
        "temperature_naive.png",
        "eta.png",
        "summary.json",
        "metrics.json",
        "temperature_error.png",
    ):
        assert (th / f).is_file(), f
    import json

    m = json.loads((th / "metrics.json").read_text())
    assert m["corrected"]["mae_K"] < 1e-3 < m["naive"]["mae_K"]
    col = trimesh.load(th / "mesh_colored.ply", process=False)
    assert col.visual.vertex_colors.shape == (len(col.vertices), 4)
    assert main(["thermography", str(run), str(sphere_scene), "--theta-max", "120"]) == 1
    assert "--theta-max" in capsys.readouterr().err


def test_demo_helper_and_report_section(sphere_scene, tmp_path):
    """The demo's thermography step and its report section (the demo runs it after
    evaluate)."""
    from tpmvs.cli.demo import _thermography
    from tpmvs.data.io import load_scene
    from tpmvs.evaluate.summary import write_report

    run = tmp_path / "run"
    run.mkdir()
    (run / "mesh.ply").write_bytes((sphere_scene / "gt" / "mesh.ply").read_bytes())
    times: dict[str, str] = {}
    th = _thermography(run, sphere_scene, times)
    assert th is not None and "thermography" in times
    assert th["metrics"]["corrected"]["mae_K"] < 1e-3
    scene = load_scene(sphere_scene)
    page = write_report(scene, run, {}, out_dir=tmp_path, thermography=th).read_text()
    assert "3D thermography" in page and "run/thermography/temperature.png" in page
    assert "0.00 K /" in page  # the corrected error, printed beside the naive one


def test_ingest_learns_counts_to_radiance_from_references(tmp_path):
    """A blackbody patch and the room, in counts of a known linear camera: the learned
    map is that camera's, and the thermography reads radiance through it."""
    from tpmvs.capture.radiometry import learn_radiometry

    a, b = 0.004, -3.0  # radiance of one polarizer image = a · counts + b
    N, H, W = 3, 20, 30
    L_room, L_bb = float(band_radiance(T_ENV)), float(band_radiance(333.15))
    img = np.full((N, H, W, 4), (0.5 * L_room - b) / a)
    img[:, 2:6, 3:9] = (0.5 * (0.98 * L_bb + 0.02 * L_room) - b) / a
    masks = np.zeros((N, H, W), bool)
    masks[:, 10:16, 12:20] = True
    entry = {
        "references": [
            {"region": [3, 2, 9, 6], "t_K": 333.15, "emissivity": 0.98},
            {"background": True, "t_K": T_ENV},
        ],
        "t_ambient_K": T_ENV,
    }
    r = learn_radiometry(entry, img, masks, tmp_path / "capture.json")
    assert r["gain"] == pytest.approx(a, rel=1e-9) and r["offset"] == pytest.approx(b, abs=1e-7)
    m = _modality({"image_units": "counts", "radiometry": r}, np.zeros((1, 12, 16, 3)))
    assert scene_radiometry(m).gain == pytest.approx(a)
    with pytest.raises(SceneError, match=r"capture\.json.*different temperatures"):
        learn_radiometry(
            {"references": [entry["references"][1]] * 2}, img, masks, tmp_path / "capture.json"
        )
    with pytest.raises(SceneError, match="not inside"):
        bad = {"references": [{"region": [0, 0, 99, 5], "t_K": 300.0}, entry["references"][1]]}
        learn_radiometry(bad, img, masks, tmp_path / "capture.json")


def test_counts_scene_reads_radiance_through_its_encoding(tmp_path):
    """A scene written as 14-bit counts (scene.json encoding gain) measures as the
    float scene does, up to the quantisation (a step of ≈ 6 mK)."""
    from tpmvs.data.io import load_scene
    from tpmvs.simulate import SimConfig, simulate_scene
    from tpmvs.simulate.config import Sensor
    from tpmvs.thermography import measure

    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    cfg = SimConfig(
        n_views=8,
        sensor=Sensor(width=96, height=80, focal_mm=4.5),
        netd_K=0.0,
        counts14=True,
        eta=1.6,
    )
    simulate_scene(mesh, tmp_path / "c", cfg)
    scene = load_scene(tmp_path / "c", modalities=("thermal",))
    assert scene.meta["modalities"]["thermal"]["encoding"]["dtype"] == "uint16"
    gt = trimesh.load(tmp_path / "c" / "gt" / "mesh.ply", process=False)
    res, rad, _ = measure(gt, scene, ThermographyConfig())
    seen = res.n_views > 0
    assert rad.absolute
    assert np.abs(res.temperature_K[seen] - cfg.t_object_K).mean() < 0.02
    assert np.abs(res.eta[seen] - 1.6).mean() < 0.005


def test_without_radiometry_eta_still_measured_and_output_says_so(sphere_scene, tmp_path):
    """Values of unknown gain and offset: η is unchanged (the DoLP does not depend on
    them); the summary says the temperature is relative."""
    from tpmvs.data.io import load_scene
    from tpmvs.thermography import measure
    from tpmvs.thermography.outputs import write_outputs

    scene = load_scene(sphere_scene, modalities=("thermal",))
    th = scene.thermal
    th.stokes = th.stokes * 37.0 + np.array([500.0, 0.0, 0.0], np.float32)  # counts
    th.images = None  # the noise then comes from the background
    th.meta = {"image_units": "counts"}
    gt = trimesh.load(sphere_scene / "gt" / "mesh.ply", process=False)
    cfg = ThermographyConfig()
    res, rad, info = measure(gt, scene, cfg)
    seen = res.n_views > 0
    assert not rad.absolute
    assert np.abs(res.eta[seen] - ETA).max() < 1e-3
    s = write_outputs(tmp_path / "th", gt, scene, res, rad, info, cfg, renders=False)
    assert s["absolute"] is False and "relative temperature only" in s["note"]
