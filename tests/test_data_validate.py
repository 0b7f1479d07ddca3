"""Each fault of SPEC §2, made by corrupting a freshly written scene: validate_scene
names the file and the fault, load_scene raises SceneError naming the same file,
and ``tpmvs validate`` prints it and exits 1."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile

from test_data_io import make_scene
from tpmvs.cli.main import main
from tpmvs.data import load_scene, validate_scene, write_scene
from tpmvs.errors import SceneError


def _edit_json(root: Path, **changes) -> None:
    meta = json.loads((root / "scene.json").read_text())
    meta["modalities"]["thermal"].update(changes)
    (root / "scene.json").write_text(json.dumps(meta))


def _edit_cameras(root: Path, **changes) -> None:
    p = root / "thermal" / "cameras.npz"
    with np.load(p) as z:
        arrays = dict(z)
    for k, v in changes.items():
        if v is None:
            del arrays[k]
        else:
            arrays[k] = v
    np.savez(p, **arrays)


def missing_image(r):
    (r / "thermal/images/001_045.tiff").unlink()
    return "thermal/images/001_045.tiff", "missing"


def wrong_size_image(r):
    tifffile.imwrite(r / "thermal/images/002_090.tiff", np.ones((12, 15), np.float32))
    return "thermal/images/002_090.tiff", "15x12"


def nan_pixel(r):
    p = r / "thermal/images/000_135.tiff"
    img = tifffile.imread(p)
    img[4, 7] = np.nan
    tifffile.imwrite(p, img)
    return "thermal/images/000_135.tiff", "u=7, v=4"


def empty_mask(r):
    cv2.imwrite(str(r / "thermal/masks/002.png"), np.zeros((12, 16), np.uint8))
    return "thermal/masks/002.png", "empty"


def broken_npz(r):
    (r / "thermal/cameras.npz").write_bytes(b"PK\x03\x04 this is not a zip archive")
    return "thermal/cameras.npz", "cannot be read"


def singular_world_mat(r):
    P = np.eye(4)
    P[:3, :3] = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]])
    _edit_cameras(r, world_mat_1=P)
    return "thermal/cameras.npz", "world_mat_1"


def nan_world_mat(r):
    _edit_cameras(r, world_mat_0=np.full((4, 4), np.nan))
    return "thermal/cameras.npz", "world_mat_0"


def missing_scale_mat(r):
    _edit_cameras(r, scale_mat_2=None)
    return "thermal/cameras.npz", "scale_mat_2"


def different_scale_mat(r):
    _edit_cameras(r, scale_mat_1=np.diag([2.0, 2.0, 2.0, 1.0]))
    return "thermal/cameras.npz", "same for all"


def singular_scale_mat(r):
    _edit_cameras(r, scale_mat_0=np.zeros((4, 4)))
    return "thermal/cameras.npz", "invertible"


def two_angles_mod_pi(r):
    _edit_json(r, polarizer_angles_deg=[0, 45, 180, 225])
    return "scene.json", "2 distinct angles"


def too_few_views_in_json(r):
    _edit_json(r, views=2)
    return "thermal/cameras.npz", "world_mat_2 beyond"


def too_many_views_in_json(r):
    _edit_json(r, views=4)
    return "thermal/cameras.npz", "no world_mat_3"


def width_mismatch(r):
    _edit_json(r, width=17)  # masks are read first, so the first fault is mask 000
    return "thermal/masks/000.png", "scene.json says 17x12"


def missing_scene_json(r):
    (r / "scene.json").unlink()
    return "scene.json", "missing"


def wrong_format(r):
    meta = json.loads((r / "scene.json").read_text())
    meta["format"] = "idr"
    (r / "scene.json").write_text(json.dumps(meta))
    return "scene.json", "tpmvs-scene/1"


def missing_mask(r):
    (r / "thermal/masks/000.png").unlink()
    return "thermal/masks/000.png", "missing"


def unknown_kind(r):
    _edit_json(r, kind="hdr")
    return "scene.json", "'hdr'"


def extra_view_files(r):
    _edit_json(r, views=2)
    _edit_cameras(r, world_mat_2=None, scale_mat_2=None)
    return "thermal/images/002_000.tiff", "beyond the views = 2"


def non_unit_normals(r):
    (r / "gt/thermal_normals").mkdir(parents=True)
    for i in range(3):
        n = np.full((12, 16, 3), np.nan, np.float32)
        n[3:9, 4:12] = (0.0, 0.0, 2.0 if i == 1 else 1.0)
        np.save(r / f"gt/thermal_normals/{i:03d}.npy", n)
    return "gt/thermal_normals/001.npy", "not 1"


def broken_gt_mesh(r):
    (r / "gt").mkdir()
    (r / "gt/mesh.ply").write_text("ply\nformat nonsense\n")
    return "gt/mesh.ply", "mesh"


CORRUPTIONS = [
    missing_image, wrong_size_image, nan_pixel, empty_mask, broken_npz, singular_world_mat,
    nan_world_mat, missing_scale_mat, different_scale_mat, singular_scale_mat,
    two_angles_mod_pi, too_few_views_in_json, too_many_views_in_json, width_mismatch,
    missing_scene_json, wrong_format, missing_mask, unknown_kind, non_unit_normals,
    broken_gt_mesh, extra_view_files,
]  # fmt: skip


@pytest.fixture
def scene_dir(tmp_path) -> Path:
    return write_scene(tmp_path / "scene", make_scene())


def test_clean_scene_has_no_problem(scene_dir, capsys):
    assert validate_scene(scene_dir) == []
    assert main(["validate", str(scene_dir)]) == 0
    assert "OK" in capsys.readouterr().out


@pytest.mark.parametrize("corrupt", CORRUPTIONS, ids=lambda f: f.__name__)
def test_fault_is_named_by_validate_load_and_cli(scene_dir, corrupt, capsys):
    rel, words = corrupt(scene_dir)
    errors = [p for p in validate_scene(scene_dir) if p.severity == "error"]
    assert errors, "validate_scene found nothing"
    hits = [p for p in errors if p.path == scene_dir / rel and words in p.fault]
    assert hits, f"no error on {rel} saying {words!r}: {errors}"
    with pytest.raises(SceneError) as e:
        load_scene(scene_dir)
    assert e.value.path == scene_dir / rel
    assert main(["validate", str(scene_dir)]) == 1
    out = capsys.readouterr().out
    assert str(scene_dir / rel) in out and "INVALID" in out.splitlines()[-1]


def test_all_faults_are_collected_in_one_pass(scene_dir):
    missing_image(scene_dir)
    empty_mask(scene_dir)
    nan_pixel(scene_dir)
    paths = {p.path.relative_to(scene_dir).as_posix() for p in validate_scene(scene_dir)}
    assert {"thermal/images/001_045.tiff", "thermal/masks/002.png"} <= paths
    assert "thermal/images/000_135.tiff" in paths


def test_warnings_do_not_fail(scene_dir, capsys):
    m = cv2.imread(str(scene_dir / "thermal/masks/001.png"), cv2.IMREAD_UNCHANGED)
    m[m == 255] = 200  # soft mask: usable, but not 0/255
    cv2.imwrite(str(scene_dir / "thermal/masks/001.png"), m)
    problems = validate_scene(scene_dir)
    assert [p.severity for p in problems] == ["warning"]
    assert problems[0].path == scene_dir / "thermal/masks/001.png"
    np.testing.assert_array_equal(load_scene(scene_dir).thermal.masks[1], m > 127)
    assert main(["validate", str(scene_dir)]) == 0
    assert "masks/001.png: warning:" in capsys.readouterr().out
    assert main(["validate", "--quiet", str(scene_dir)]) == 0
    assert "masks/001.png" not in capsys.readouterr().out


def test_unphysical_stokes_warns(tmp_path):
    sc = make_scene(kind="stokes")
    sc.thermal.stokes[..., 1] = 3.0 * sc.thermal.stokes[..., 0]  # DoLP = 3
    root = write_scene(tmp_path / "s", sc)
    problems = validate_scene(root)
    assert [(p.severity, p.path) for p in problems] == [("warning", root / "thermal")]
    assert "DoLP > 1" in problems[0].fault


@pytest.mark.parametrize("where", ["nowhere", "file.txt"])
def test_validate_never_raises_on_non_folders(tmp_path, where):
    p = tmp_path / where
    if where.endswith(".txt"):
        p.write_text("hello")
    problems = validate_scene(p)
    assert len(problems) == 1 and problems[0].path == p and problems[0].severity == "error"
    with pytest.raises(SceneError):
        load_scene(p)
