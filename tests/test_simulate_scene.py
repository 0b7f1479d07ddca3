"""simulate_scene and `tpmvs simulate`: the folder written reads back through
tpmvs.data, validates clean, and records how it was made."""

from __future__ import annotations

import dataclasses
import json
import sys
import types

import numpy as np
import pytest
import trimesh

from tpmvs import physics
from tpmvs.cli.main import build_parser, main
from tpmvs.data import load_scene, validate_scene
from tpmvs.simulate import Sensor, SimConfig, load_object, simulate_scene
from tpmvs.simulate.scene import auto_distance

SMALL = Sensor(width=40, height=32, pitch_um=96.0)
CFG = SimConfig(n_views=3, sensor=SMALL, seed=3)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "scene"
    mesh = load_object("vase", size_m=0.15)
    return mesh, out, simulate_scene(mesh, out, CFG, progress=False)


def test_written_scene_reads_back_and_validates(written):
    mesh, out, scene = written
    assert validate_scene(out) == []
    back = load_scene(out)
    th = back.thermal
    np.testing.assert_array_equal(th.images, scene.thermal.images)
    np.testing.assert_array_equal(th.masks, scene.thermal.masks)
    np.testing.assert_allclose(th.R, scene.thermal.R, atol=1e-9)
    np.testing.assert_allclose(th.scale_mat, scene.thermal.scale_mat)
    gt = trimesh.load(out / "gt" / "mesh.ply")
    np.testing.assert_allclose(gt.bounds, mesh.bounds, atol=1e-6)
    n = back.gt.thermal_normals
    assert np.isnan(n[~th.masks]).all()
    np.testing.assert_allclose(np.linalg.norm(n[th.masks], axis=-1), 1, atol=1e-5)


def test_scene_json_records_the_simulation(written):
    _, out, _ = written
    meta = json.loads((out / "scene.json").read_text())
    sim = meta["simulation"]
    assert meta["units"] == "m"
    assert (sim["t_object_K"], sim["t_env_K"], sim["eta"], sim["netd_K"]) == (
        318.15,
        296.15,
        1.5,
        0.04,
    )
    assert sim["sensor"]["width"] == 40 and sim["seed"] == 3
    th = meta["modalities"]["thermal"]
    assert th["polarizer_angles_deg"] == [0, 45, 90, 135] and th["views"] == 3


def test_scale_mat_sphere_holds_the_object_and_cameras_see_it(written):
    mesh, _, scene = written
    S = scene.thermal.scale_mat
    x = (np.linalg.inv(S) @ np.c_[mesh.vertices, np.ones(len(mesh.vertices))].T)[:3]
    assert np.linalg.norm(x, axis=0).max() < 1.0
    assert scene.thermal.masks.any(axis=(1, 2)).all()


def test_auto_distance_fills_seventy_percent_of_the_frame():
    mesh = load_object("sphere", size_m=0.15)
    cfg = SimConfig(n_views=1, sensor=Sensor(width=80, height=64, pitch_um=48.0), netd_K=0)
    scene = simulate_scene(mesh, None, cfg, progress=False)
    d = auto_distance(mesh, cfg)
    bbox_sphere = 0.075  # the sphere round the bounding box (diagonal 0.15)
    assert 2 * cfg.sensor.f_px * np.tan(np.arcsin(bbox_sphere / d)) == pytest.approx(0.7 * 64)
    rows = np.flatnonzero(scene.thermal.masks[0].any(axis=1))
    r = 0.15 / (2 * np.sqrt(3))  # the sphere itself
    expected = 2 * cfg.sensor.f_px * np.tan(np.arcsin(r / d))
    assert abs((rows[-1] - rows[0] + 1) - expected) <= 2


def test_counts14_round_trip_within_half_a_count(tmp_path):
    cfg = dataclasses.replace(CFG, counts14=True, n_views=1)
    scene = simulate_scene(load_object("sphere"), tmp_path / "c", cfg, progress=False)
    enc = json.loads((tmp_path / "c" / "scene.json").read_text())["modalities"]["thermal"][
        "encoding"
    ]
    assert enc["dtype"] == "uint16" and enc["bits"] == 14
    assert enc["gain"] * 16383 == pytest.approx(1.25 * physics.band_radiance(318.15))
    back = load_scene(tmp_path / "c").thermal.images
    assert np.abs(back - scene.thermal.images).max() <= 0.5 * enc["gain"] * (1 + 1e-6)


def test_eta_count_must_match_parts():
    with pytest.raises(Exception, match="eta"):
        simulate_scene(load_object("sphere"), None, dataclasses.replace(CFG, eta=(1.5, 2.0)))


def test_bad_config_names_the_field():
    for field, value in (("n_views", 0), ("t_env_K", -1.0), ("eta", 0.5), ("netd_K", -0.1)):
        with pytest.raises(ValueError, match=field):
            SimConfig(**{field: value})


def test_visible_hook_calls_the_renderer(monkeypatch, tmp_path):
    calls = {}

    def visible_cameras(cams, R, t, width, height, f_px):
        calls["baseline"], calls["size"] = t, (width, height)
        return list(cams)

    def render_visible(mesh, cams, material, **kw):
        calls["material"] = material
        n, h, w = len(cams), cams[0].height, cams[0].width
        return {
            "images": np.full((n, h, w, 4), 0.25, np.float32),
            "masks": np.ones((n, h, w), bool),
        }

    fake = types.ModuleType("tpmvs.simulate.visible")
    fake.visible_cameras, fake.render_visible = visible_cameras, render_visible
    fake.VISIBLE_F_PX, fake.VISIBLE_WIDTH = 1000.0, 612
    monkeypatch.setitem(sys.modules, "tpmvs.simulate.visible", fake)
    # once the real module was imported, `from tpmvs.simulate import visible` reads the attribute
    monkeypatch.setattr(sys.modules["tpmvs.simulate"], "visible", fake, raising=False)
    cfg = dataclasses.replace(CFG, visible=True, material="glass", n_views=1, visible_size=(40, 32))
    scene = simulate_scene(load_object("sphere"), tmp_path / "v", cfg, progress=False)
    assert calls["material"] == "glass" and calls["baseline"][0] == -0.05
    assert calls["size"] == (40, 32)
    back = load_scene(tmp_path / "v")
    assert scene.visible is not None and back.visible is not None
    n = back.gt.visible_normals
    assert n.shape == (1, 32, 40, 3) and np.isfinite(n).any() and np.isnan(n).any()


def test_cli_simulate_writes_a_valid_scene(tmp_path, capsys):
    out = tmp_path / "cli"
    argv = [
        "simulate",
        "bottle",
        str(out),
        "--views",
        "2",
        "--resolution",
        "40",
        "32",
        "--netd",
        "0.05",
        "--seed",
        "7",
        "--hot-point",
        "--quiet",
    ]
    assert main(argv) == 0
    assert validate_scene(out) == []
    sim = json.loads((out / "scene.json").read_text())["simulation"]
    assert sim["netd_K"] == 0.05 and sim["seed"] == 7 and len(sim["hot_sources"]) == 1
    assert sim["object"] == "bottle" and sim["distance_m"] > 0
    assert "wrote" in capsys.readouterr().out


def test_cli_simulate_reports_a_missing_mesh(tmp_path, capsys):
    assert main(["simulate", str(tmp_path / "nope.obj"), str(tmp_path / "o"), "--quiet"]) == 1
    assert "nope.obj" in capsys.readouterr().err


def test_cli_help_explains_every_option():
    sub = build_parser()._subparsers._group_actions[0].choices["simulate"]
    for action in sub._actions:
        if action.option_strings and action.dest != "help":
            assert action.help and len(action.help) > 10, action.dest


@pytest.mark.parametrize("name", ["sphere", "bottle", "tumbler"])
def test_every_builtin_simulates_to_a_valid_scene(name, tmp_path):
    eta = (1.5, 1.8) if name == "tumbler" else 1.5
    cfg = dataclasses.replace(CFG, n_views=2, eta=eta)
    simulate_scene(load_object(name), tmp_path / name, cfg, progress=False)
    assert validate_scene(tmp_path / name) == []
