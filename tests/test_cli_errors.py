"""Bad input through the command line: one line ``tpmvs CMD: error: WHAT: FAULT``,
exit code 1 (argparse's own errors: 2), never a traceback; outputs written atomically.

Each case here is a fault a user hit in acceptance testing (a regression test per fix).
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import PurePosixPath

import numpy as np
import pytest
import tifffile

from tpmvs._atomic import (
    atomic_path,
    atomic_save_npy,
    atomic_save_npz,
    atomic_write_json,
    atomic_write_text,
    to_jsonable,
)
from tpmvs.cli.main import main
from tpmvs.errors import SceneError


def _fails(argv, capsys, *needles, code=1):
    """Run ``tpmvs argv``; assert exit ``code`` and one error line holding ``needles``."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:  # argparse's own errors exit from inside parse_args
        rc = e.code
    assert rc == code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"tpmvs {argv[0]}: error: "), err
    for n in needles:
        assert n in last, (n, last)
    return last


@pytest.mark.parametrize(
    ("option", "needle"),
    [
        (["--t-object", "-5"], "t_object_K: must be a temperature > 0 K"),
        (["--t-env", "nan"], "t_env_K: must be a temperature > 0 K"),
        (["--eta", "1.0"], "eta: must be a refractive index > 1"),
        (["--views", "0"], "n_views: must be at least 1 view"),
        (["--netd", "-1"], "netd_K: must be >= 0 K"),
        (["--average", "0"], "n_average"),
        (["--extinction", "0.5"], "extinction_ratio: must be T_max/T_min > 1"),
        (["--elevation", "90"], "elevation_deg: must be in (-90, 90)"),
        (["--resolution", "0", "10"], "--resolution: W and H must be >= 1"),
        (["--distance", "0.05"], "distance_m: 0.05 m puts the camera inside"),
        (["--size", "0"], "size_m"),
        (["--max-edge-px", "-1"], "--max-edge-px: must be 0 or a positive number"),
        (["--max-edge-px", "nan"], "--max-edge-px: must be 0 or a positive number"),
    ],
)
def test_simulate_refuses_out_of_range_values(tmp_path, capsys, option, needle):
    out = tmp_path / "scene"
    _fails(["simulate", "sphere", out, "--quiet", *option], capsys, needle)
    assert not out.exists()  # nothing half-written


def test_simulate_names_a_bad_mesh_file(tmp_path, capsys):
    bad = tmp_path / "notes.obj"
    bad.write_text("hello\n")
    _fails(["simulate", bad, tmp_path / "s", "--quiet"], capsys, str(bad))
    _fails(["simulate", "vaze", tmp_path / "s", "--quiet"], capsys, "'vaze'", "built-in")
    _fails(["simulate", "vase", tmp_path / "s", "--material", "wood"], capsys, "wood", code=2)


def test_simulate_keeps_a_real_scene_unless_forced(tmp_path, capsys):
    real = tmp_path / "real"
    real.mkdir()
    (real / "scene.json").write_text(json.dumps({"format": "tpmvs-scene/1", "modalities": {}}))
    argv = ["simulate", "sphere", real, "--quiet", "--views", "1", "--resolution", "16", "16"]
    _fails(argv, capsys, str(real), "--force")
    assert "simulation" not in json.loads((real / "scene.json").read_text())
    assert main([str(a) for a in [*argv, "--force"]]) == 0
    assert "simulation" in json.loads((real / "scene.json").read_text())
    assert main([str(a) for a in argv]) == 0  # a simulated scene is replaced without asking


def test_simulate_out_below_a_file(tmp_path, capsys):
    f = tmp_path / "file.txt"
    f.write_text("x")
    argv = ["simulate", "sphere", f / "scene", "--quiet", "--views", "1", "--resolution", "8", "8"]
    _fails(argv, capsys, str(tmp_path), f"cannot create the folder: {f} is a file")


def test_polarimetry_mask_of_pure_noise(tmp_path, capsys):
    rng = np.random.default_rng(0)
    paths = []
    for k in range(4):  # pure noise: no level stands out of the spread, so no object
        paths.append(tmp_path / f"{k}.tiff")
        tifffile.imwrite(paths[-1], rng.uniform(0, 1, (16, 16)).astype(np.float32))
    argv = ["polarimetry", *paths, "--out", tmp_path / "o", "--mask", "hot"]
    _fails(argv, capsys, "--mask", "no hot object")


def test_validate_names_the_camera_matrix(tmp_path, capsys):
    scene = tmp_path / "s"
    assert (
        main(
            [
                "simulate",
                "sphere",
                str(scene),
                "--quiet",
                "--views",
                "2",
                "--resolution",
                "16",
                "16",
            ]
        )
        == 0
    )
    cams = dict(np.load(scene / "thermal" / "cameras.npz"))
    cams["world_mat_1"] = np.zeros((4, 4))
    np.savez(scene / "thermal" / "cameras.npz", **cams)
    capsys.readouterr()
    assert main(["validate", str(scene)]) == 1
    out = capsys.readouterr().out
    assert "cameras.npz: error: world_mat_1: its left 3x3 block is singular" in out


def test_a_corrupt_stl_names_the_file_not_a_missing_module(tmp_path, capsys):
    bad = tmp_path / "noise.stl"
    bad.write_bytes(bytes(np.random.default_rng(1).integers(0, 256, 300, dtype=np.uint8)))
    _fails(["simulate", bad, tmp_path / "s", "--quiet"], capsys, str(bad), "not a valid .stl")


def test_validate_and_simulate_share_mesh_messages(tmp_path, capsys):
    scene = tmp_path / "s"
    argv = ["simulate", "sphere", scene, "--quiet", "--views", "1", "--resolution", "8", "8"]
    assert main([str(a) for a in argv]) == 0
    (scene / "gt" / "mesh.ply").write_text("not a ply")
    capsys.readouterr()
    assert main(["validate", str(scene)]) == 1
    assert "gt/mesh.ply: error: cannot be read as a mesh" in capsys.readouterr().out
    _fails(
        ["simulate", scene / "gt" / "mesh.ply", tmp_path / "t"], capsys, "cannot be read as a mesh"
    )


def test_polarimetry_out_is_a_file(tmp_path, capsys):
    raw = tmp_path / "raw.npy"
    np.save(raw, np.ones((4, 6)))
    out = tmp_path / "taken.txt"
    out.write_text("keep me")
    _fails(["polarimetry", raw, "--out", out], capsys, str(out), "not a folder")
    assert out.read_text() == "keep me"
    _fails(["polarimetry", raw, "--out", out / "sub"], capsys, "cannot create the folder")


def test_polarimetry_odd_mosaic_names_the_file(tmp_path, capsys):
    raw = tmp_path / "odd.npy"
    np.save(raw, np.ones((7, 9)))
    _fails(["polarimetry", raw, "--out", tmp_path / "o"], capsys, str(raw), "9x7", "even")


@pytest.mark.parametrize("value", ["0", "-1", "1.5"])
def test_polarimetry_dolp_max_out_of_range(tmp_path, capsys, value):
    raw = tmp_path / "raw.npy"
    np.save(raw, np.ones((4, 6)))
    _fails(["polarimetry", raw, "--out", tmp_path / "o", "--dolp-max", value], capsys, "--dolp-max")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("value", ["0", "1", "-0.2"])
def test_polarimetry_mask_level_out_of_range(tmp_path, capsys, value):
    raw = tmp_path / "raw.npy"
    np.save(raw, np.ones((4, 6)))
    argv = ["polarimetry", raw, "--out", tmp_path / "o", "--mask", "hot", "--mask-level", value]
    _fails(argv, capsys, "--mask-level")
    assert not (tmp_path / "o").exists()


def test_polarimetry_images_of_different_sizes(tmp_path, capsys):
    paths = []
    for k, shape in enumerate([(8, 8), (8, 8), (9, 8)]):
        paths.append(tmp_path / f"{k}.tiff")
        tifffile.imwrite(paths[-1], np.ones(shape, np.float32))
    argv = ["polarimetry", *paths, "--angles", "0", "60", "120", "--out", tmp_path / "o"]
    _fails(argv, capsys, str(paths[2]), "differs")


def _capture(tmp_path, **meta):
    root = tmp_path / "capture"
    (root / "views" / "000").mkdir(parents=True)
    board = {"kind": "circles_asymmetric", "rows": 11, "cols": 4, "spacing_m": 0.02}
    d = {
        "format": "tpmvs-capture/1",
        "views": 1,
        "thermal": {"kind": "angles", "polarizer_angles_deg": [0, 45, 90, 135]},
    }
    d["thermal"]["calibration_board"] = board
    d.update(meta)
    (root / "capture.json").write_text(json.dumps(d))
    return root


def test_calibrate_out_is_a_folder_refused_before_calibrating(tmp_path, capsys):
    root = _capture(tmp_path)
    _fails(["calibrate", root, "--out", tmp_path], capsys, str(tmp_path), "is a folder")


@pytest.mark.parametrize("views", [0, -2, "six", 2.5, True])
def test_capture_views_must_be_a_positive_integer(tmp_path, capsys, views):
    root = _capture(tmp_path, views=views)
    _fails(["ingest", root, tmp_path / "scene"], capsys, "capture.json", "views: must be")


MARKERS = {"dictionary": "DICT_4X4_50", "markers_x": 5, "markers_y": 5}


@pytest.mark.parametrize(
    ("meta", "needle"),
    [
        ({"markers": {**MARKERS, "markers_x": 0}}, "markers.markers_x: must be an integer >= 1"),
        ({"markers": {**MARKERS, "marker_length_m": -1}}, "markers.marker_length_m"),
        ({"markers": {**MARKERS, "markers_y": 11}}, "need more ids than DICT_4X4_50 has (50)"),
        ({"markers": "aruco"}, "markers: must be an object"),
        ({"bounding_sphere": {"radius": -1, "center": [0, 0]}}, "bounding_sphere must be"),
        ({"visible": {"kind": "mosaic", "bits": 0}}, "visible.bits: must be a bit depth"),
    ],
)
def test_capture_json_values_checked_before_calibrating(tmp_path, capsys, meta, needle):
    root = _capture(tmp_path, **meta)
    _fails(["ingest", root, tmp_path / "scene"], capsys, "capture.json", needle)


def test_capture_angles_must_be_whole_degrees(tmp_path, capsys):
    root = _capture(tmp_path)
    meta = json.loads((root / "capture.json").read_text())
    for bad in ("0,45,90", [0, 22.5, 45, 90]):
        meta["thermal"]["polarizer_angles_deg"] = bad
        (root / "capture.json").write_text(json.dumps(meta))
        _fails(["calibrate", root], capsys, "thermal.polarizer_angles_deg: must be a list of whole")


def test_capture_json_not_an_object(tmp_path, capsys):
    root = _capture(tmp_path)
    (root / "capture.json").write_text("[1, 2]")
    _fails(["calibrate", root], capsys, "capture.json", "JSON object")


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path):
    path = tmp_path / "a.json"
    atomic_write_json(path, {"x": np.float32(1.5), "y": np.arange(2), "z": float("nan")})
    assert json.loads(path.read_text()) == {"x": 1.5, "y": [0, 1], "z": None}
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o644
    with pytest.raises(RuntimeError), atomic_path(path) as tmp:
        tmp.write_text("half")
        raise RuntimeError("crash mid-write")
    assert json.loads(path.read_text())["x"] == 1.5
    assert os.listdir(tmp_path) == ["a.json"]  # no temporary left behind


def test_atomic_writers_round_trip_and_name_bad_paths(tmp_path):
    a = np.arange(6.0).reshape(2, 3)
    np.testing.assert_array_equal(np.load(atomic_save_npy(tmp_path / "a.npy", a)), a)
    with np.load(atomic_save_npz(tmp_path / "b.npz", s=a)) as z:
        np.testing.assert_array_equal(z["s"], a)
    assert atomic_write_text(tmp_path / "deep" / "t.txt", "é").read_text("utf-8") == "é"
    with pytest.raises(SceneError, match="is a folder"):
        atomic_write_text(tmp_path, "x")
    atomic_write_text(tmp_path / "t.txt", "a file, not a folder")
    with pytest.raises(SceneError, match="cannot create the folder"):
        atomic_write_text(tmp_path / "t.txt" / "x.txt", "x")
    assert sorted(os.listdir(tmp_path)) == ["a.npy", "b.npz", "deep", "t.txt"]


def test_to_jsonable_matches_json_types():
    x = {1: (np.int64(2), np.bool_(True)), "p": PurePosixPath("/x/y"), "inf": np.inf}
    out = to_jsonable(x)
    assert out == {"1": [2, True], "p": "/x/y", "inf": None}
    assert json.loads(json.dumps(out, allow_nan=False)) == out


def test_python_dash_m_runs_the_cli():
    import subprocess
    import sys

    r = subprocess.run(
        [sys.executable, "-m", "tpmvs", "validate", "/nonexistent/scene"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 1 and "is not a folder" in r.stdout + r.stderr


def test_read_stack_blames_the_frame_of_the_wrong_size(tmp_path):
    from tpmvs.capture.layout import read_stack

    paths = [tmp_path / f"090_{k}.tiff" for k in range(3)]
    for p, shape in zip(paths, [(100, 100), (256, 320), (256, 320)]):
        tifffile.imwrite(p, np.ones(shape, np.float32))
    with pytest.raises(SceneError, match=r"090_0.tiff: is 100x100 pixels, the camera is 320x256"):
        read_stack(paths, str(tmp_path), (320, 256))
    with pytest.raises(SceneError, match=r"090_1.tiff: size \(320, 256\) differs from 090_0"):
        read_stack(paths, str(tmp_path))  # without a known size: against the first frame
    np.testing.assert_array_equal(read_stack(paths[1:], str(tmp_path), (320, 256)), 1.0)


def test_simulate_refuses_a_folder_of_other_files_before_rendering(tmp_path, capsys, monkeypatch):
    import tpmvs.simulate

    def no_render(*args, **kwargs):
        raise AssertionError("rendered before refusing OUT")

    monkeypatch.setattr(tpmvs.simulate, "simulate_scene", no_render)
    other = tmp_path / "photos"
    other.mkdir()
    (other / "holiday.jpg").write_bytes(b"x")
    _fails(["simulate", "sphere", other, "--quiet", "--force"], capsys, "not a tpmvs scene folder")
    assert (other / "holiday.jpg").read_bytes() == b"x"


def test_ingest_refuses_a_non_scene_target_before_calibrating(tmp_path, capsys):
    root = _capture(tmp_path)  # no calibration images: calibrating would fail
    target = tmp_path / "notes.txt"
    target.write_text("keep")
    _fails(["ingest", root, target, "--force"], capsys, str(target), "not a tpmvs scene folder")
    assert target.read_text() == "keep"


def _reconstruct_args(*extra):
    import argparse

    from tpmvs.cli import reconstruct as R

    ap = argparse.ArgumentParser()
    R.register(ap.add_subparsers())
    return R, ap.parse_args(["reconstruct", "scene", "out", *extra])


def test_reconstruct_set_overrides_nested_options():
    R, args = _reconstruct_args(
        "--preset", "paper", "--set", "lr=1e-4", "--set", "surface_points=detached",
        "--set", "field.width=256", "--set", "max_minutes=null", "--epochs", "3",
    )  # fmt: skip
    cfg = R.build_config(args)
    assert cfg.lr == 1e-4 and cfg.surface_points == "detached" and cfg.field.width == 256
    assert cfg.max_minutes is None and cfg.epochs == 3
    assert cfg.field.n_freqs == 10  # untouched nested options keep the preset's value


@pytest.mark.parametrize(
    "item, needle", [("lr", "KEY=VALUE"), ("learning_rate=1", "learning_rate"),
                     ("field.depht=4", "depht")],
)  # fmt: skip
def test_reconstruct_set_names_a_bad_override(item, needle):
    from tpmvs.errors import InputError

    R, args = _reconstruct_args("--set", item)
    with pytest.raises(InputError, match=needle):
        R.build_config(args)
