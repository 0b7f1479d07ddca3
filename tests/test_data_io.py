"""Scene folder write -> load round trips (SPEC §2), per input kind and encoding."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile

from tpmvs.data import GroundTruth, Modality, Scene, load_scene, write_scene
from tpmvs.errors import InputError, SceneError
from tpmvs.geometry import bounding_sphere_scale_mat, turntable_cameras

W, H, N = 16, 12, 3
ANGLES = np.deg2rad([0.0, 45.0, 90.0, 135.0])


def make_modality(name: str = "thermal", kind: str = "polarizer_angles", seed: int = 0, **meta):
    """A tiny 3-view modality with random data of the given kind."""
    rng = np.random.default_rng(seed)
    K = np.array([[20.0, 0.0, 7.5], [0.0, 20.0, 5.5], [0.0, 0.0, 1.0]])
    cams = turntable_cameras(N, 3.0, 20.0, K, W, H)
    masks = np.zeros((N, H, W), bool)
    masks[:, 3:9, 4:12] = True
    scale_mat = bounding_sphere_scale_mat(np.array([[-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]]))
    m = Modality(name, cams, scale_mat, masks, kind=kind, meta=dict(meta))
    if kind == "polarizer_angles":  # I(α) = ½ (s0 + s1 cos 2α + s2 sin 2α), DoLP ≤ 0.5
        s0, rho, phi = (rng.uniform(a, b, (N, H, W, 1)) for a, b in ((10, 50), (0, 0.5), (0, 7)))
        m.images = (0.5 * s0 * (1 + rho * np.cos(2 * ANGLES - 2 * phi))).astype(np.float32)
        m.angles_rad = ANGLES
    elif kind == "stokes":
        s0 = rng.uniform(1.0, 2.0, (N, H, W))
        s12 = rng.uniform(-0.4, 0.4, (N, H, W, 2))
        m.stokes = np.concatenate([s0[..., None], s12], -1).astype(np.float32)
    else:
        m.aolp = rng.uniform(0.0, np.pi, (N, H, W)).astype(np.float32)
    return m


def make_scene(**kw) -> Scene:
    return Scene(Path("."), {"units": "m", "simulation": {"eta": 1.5}}, make_modality(**kw))


def write(tmp_path: Path, scene: Scene | None = None, **kw) -> Path:
    return write_scene(tmp_path / "scene", scene or make_scene(**kw))


def test_polarizer_images_round_trip_bit_exact(tmp_path):
    sc = make_scene()
    m = load_scene(write(tmp_path, sc)).thermal
    assert m.kind == "polarizer_angles"
    assert m.images.dtype == np.float32 and np.array_equal(m.images, sc.thermal.images)
    assert np.array_equal(m.masks, sc.thermal.masks) and np.array_equal(m.angles_rad, ANGLES)
    assert np.array_equal(m.scale_mat, sc.thermal.scale_mat)
    for a, b in zip(m.cameras, sc.thermal.cameras):
        for x, y in ((a.K, b.K), (a.R, b.R), (a.t, b.t)):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-12)
        assert (a.width, a.height) == (W, H)
    # SPEC §1 closed form for 0/45/90/135
    i0, i45, i90, i135 = np.moveaxis(sc.thermal.images.astype(np.float64), -1, 0)
    ref = np.stack([0.5 * (i0 + i45 + i90 + i135), i0 - i90, i45 - i135], -1)
    np.testing.assert_allclose(m.stokes, ref, rtol=1e-5, atol=1e-4)
    aolp = np.mod(0.5 * np.arctan2(ref[..., 2], ref[..., 1]), np.pi)
    d = np.abs(m.aolp - aolp)
    assert np.minimum(d, np.pi - d).max() < 1e-4


def test_files_follow_spec_layout(tmp_path):
    sc = make_scene()
    root = write(tmp_path, sc)
    meta = json.loads((root / "scene.json").read_text())
    assert meta["format"] == "tpmvs-scene/1" and meta["units"] == "m"
    assert meta["simulation"] == {"eta": 1.5}
    th = meta["modalities"]["thermal"]
    assert (th["width"], th["height"], th["views"]) == (W, H, N)
    assert th["polarizer_angles_deg"] == [0, 45, 90, 135]
    img = tifffile.imread(root / "thermal/images/002_135.tiff")
    assert img.dtype == np.float32 and np.array_equal(img, sc.thermal.images[2, ..., 3])
    mask = cv2.imread(str(root / "thermal/masks/001.png"), cv2.IMREAD_UNCHANGED)
    assert mask.dtype == np.uint8 and set(np.unique(mask)) == {0, 255}
    with np.load(root / "thermal/cameras.npz") as z:
        c = sc.thermal.cameras[1]
        P = np.vstack([c.K @ np.hstack([c.R, c.t[:, None]]), [0, 0, 0, 1]])
        np.testing.assert_allclose(z["world_mat_1"], P, atol=1e-12)
        assert np.array_equal(z["scale_mat_2"], sc.thermal.scale_mat)
    assert not list(tmp_path.glob(".scene.*")), "temporary folders left behind"


def test_uint16_counts_round_trip_and_saturation(tmp_path):
    gain, offset = 0.0125, 3.0
    enc = {"file": "tiff", "dtype": "uint16", "gain": gain, "offset": offset, "bits": 14}
    sc = make_scene(encoding=enc)
    counts = np.random.default_rng(1).integers(0, 2**14, (N, H, W, 4))
    sc.thermal.images = (gain * counts + offset).astype(np.float32)
    root = write(tmp_path, sc)
    raw = tifffile.imread(root / "thermal/images/000_090.tiff")
    assert raw.dtype == np.uint16 and np.array_equal(raw, counts[0, ..., 2])
    assert np.array_equal(load_scene(root).thermal.images, sc.thermal.images)
    assert "saturated_pixels" not in json.loads((root / "scene.json").read_text())["modalities"]
    sc.thermal.images[0, 0, 0, 0] = offset + gain * 2**15  # beyond 14 bits
    sc.thermal.images[1, 0, 0, 0] = offset - 1.0  # below zero counts
    root = write(tmp_path, sc)
    assert tifffile.imread(root / "thermal/images/000_000.tiff")[0, 0] == 2**14 - 1
    entry = json.loads((root / "scene.json").read_text())["modalities"]["thermal"]
    assert entry["saturated_pixels"] == 2


@pytest.mark.parametrize("dtype,bits", [("uint8", 8), ("uint16", 16)])
def test_visible_png_round_trip(tmp_path, dtype, bits):
    top = 2**bits - 1
    enc = {"file": "png", "dtype": dtype, "gain": 1.0 / top, "offset": 0.0, "bits": bits}
    vis = make_modality("visible", encoding=enc)
    counts = np.random.default_rng(2).integers(0, top + 1, (N, H, W, 4))
    vis.images = (counts / top).astype(np.float32)
    sc = make_scene()
    sc.visible = vis
    root = write(tmp_path, sc)
    raw = cv2.imread(str(root / "visible/images/001_045.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.dtype(dtype) and np.array_equal(raw, counts[1, ..., 1])
    loaded = load_scene(root)
    assert np.array_equal(loaded.visible.images, vis.images)
    assert load_scene(root, modalities=("thermal",)).visible is None
    assert load_scene(root, modalities=("visible",)).thermal is None


def test_visible_default_encoding_is_16_bit_png(tmp_path):
    sc = make_scene()
    sc.visible = make_modality("visible")
    sc.visible.images = np.full((N, H, W, 4), 0.5, np.float32)
    root = write(tmp_path, sc)
    raw = cv2.imread(str(root / "visible/images/000_000.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and np.all(raw == round(0.5 * 65535))


@pytest.mark.parametrize("ext", ["npy", "tiff_rgb", "tiff_planar"])
def test_stokes_kind_round_trip(tmp_path, ext):
    sc = make_scene(kind="stokes")
    root = write(tmp_path, sc)
    if ext != "npy":  # a user's stack as a 3-channel TIFF instead of .npy
        for i in range(N):
            (root / f"thermal/stokes/{i:03d}.npy").unlink()
            p, s = root / f"thermal/stokes/{i:03d}.tiff", sc.thermal.stokes[i]
            if ext == "tiff_rgb":
                tifffile.imwrite(p, s, photometric="rgb")
            else:
                tifffile.imwrite(p, np.moveaxis(s, -1, 0), photometric="minisblack")
    m = load_scene(root).thermal
    assert m.kind == "stokes" and m.images is None and m.angles_rad is None
    assert np.array_equal(m.stokes, sc.thermal.stokes)
    s = sc.thermal.stokes.astype(np.float64)
    ref = np.mod(0.5 * np.arctan2(s[..., 2], s[..., 1]), np.pi)
    d = np.abs(m.aolp - ref)
    assert np.minimum(d, np.pi - d).max() < 1e-5


def test_ground_truth_round_trip(tmp_path):
    import trimesh

    sc = make_scene()
    normals = np.full((N, H, W, 3), np.nan, np.float32)
    n = np.random.default_rng(3).normal(size=(N, 6, 8, 3))
    normals[:, 3:9, 4:12] = n / np.linalg.norm(n, axis=-1, keepdims=True)
    sc.visible = make_modality("visible")
    sc.gt = GroundTruth(thermal_normals=normals, visible_normals=normals[:, ::-1].copy())
    mesh = trimesh.creation.icosphere(subdivisions=1, radius=0.3)
    root = write_scene(tmp_path / "scene", sc, gt_mesh=mesh)
    loaded = load_scene(root)
    assert np.array_equal(loaded.gt.thermal_normals, normals, equal_nan=True)
    assert np.array_equal(loaded.gt.visible_normals, normals[:, ::-1], equal_nan=True)
    assert loaded.gt.mesh_path == root / "gt" / "mesh.ply"
    back = trimesh.load(loaded.gt.mesh_path, process=False)
    np.testing.assert_allclose(back.vertices, mesh.vertices, atol=1e-6)
    assert np.array_equal(back.faces, mesh.faces)


def test_rewrite_replaces_scene_and_refuses_other_folders(tmp_path):
    root = write(tmp_path, make_scene(seed=0))
    sc1 = make_scene(seed=1)
    write(tmp_path, sc1)
    assert np.array_equal(load_scene(root).thermal.images, sc1.thermal.images)
    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    with pytest.raises(SceneError) as e:
        write_scene(other, sc1)
    assert e.value.path == other and (other / "keep.txt").read_text() == "mine"


def test_interrupted_write_leaves_old_scene_intact(tmp_path, monkeypatch):
    sc0 = make_scene(seed=0)
    root = write(tmp_path, sc0)
    calls = []

    def failing_imwrite(*args, **kwargs):
        calls.append(1)
        if len(calls) == 5:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    real = tifffile.imwrite
    monkeypatch.setattr(tifffile, "imwrite", failing_imwrite)
    with pytest.raises(KeyboardInterrupt):
        write(tmp_path, make_scene(seed=1))
    monkeypatch.undo()
    assert np.array_equal(load_scene(root).thermal.images, sc0.thermal.images)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene"]


def test_writer_names_bad_fields(tmp_path):
    sc = make_scene()
    sc.thermal.masks = sc.thermal.masks[:, :-1]
    with pytest.raises(InputError, match=r"scene\.thermal\.masks"):
        write(tmp_path, sc)
    sc = make_scene()
    sc.thermal.angles_rad = np.deg2rad([0.0, 45.2, 45.4, 90.0])
    with pytest.raises(InputError, match="angles_rad"):
        write(tmp_path, sc)
    sc = make_scene(kind="stokes")
    sc.thermal.stokes = None
    with pytest.raises(InputError, match=r"scene\.thermal\.stokes"):
        write(tmp_path, sc)
    assert not (tmp_path / "scene").exists() and not list(tmp_path.iterdir())
