"""MVAS-style AoLP maps (16-bit PNG, aolp = value·π/65535, alpha = mask) and MVAS's
own data folders (DiLiGenT-MV ``Calib_Results.mat``, COLMAP ``sparse/0``)."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.io import savemat
from scipy.spatial.transform import Rotation

from test_data_io import make_scene
from tpmvs.data import load_scene, validate_scene, write_scene
from tpmvs.data.colmap import qvec_to_rotmat
from tpmvs.errors import SceneError
from tpmvs.geometry import normal_azimuth, pixel_grid, pixel_rays, turntable_cameras

W, H, R_SPHERE = 40, 32, 0.4
K = np.array([[40.0, 0.0, 19.5], [0.0, 40.0, 15.5], [0.0, 0.0, 1.0]])
CAMS = turntable_cameras(6, 3.0, 20.0, K, W, H)


def sphere_view(cam):
    """Mask and azimuth φ of the normals of a sphere of radius R_SPHERE at the origin."""
    o, d = pixel_rays(pixel_grid(W, H), cam.K, cam.R, cam.t)
    b = (o * d).sum(-1)
    disc = b**2 - ((o * o).sum(-1) - R_SPHERE**2)
    mask = disc > 0
    x = o + (-b - np.sqrt(np.maximum(disc, 0)))[..., None] * d
    n_cam = (cam.R @ (x / R_SPHERE)[..., None])[..., 0]
    return mask, np.where(mask, normal_azimuth(n_cam), 0.0)


def mvas_png(path: Path, value: np.ndarray, mask: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    alpha = mask.astype(np.uint16) * 65535
    cv2.imwrite(str(path), np.stack([value, value, value, alpha], -1).astype(np.uint16))


def write_maps(root: Path, names: list[str]) -> list[np.ndarray]:
    values = []
    for cam, name in zip(CAMS, names):
        mask, phi = sphere_view(cam)
        v = np.rint(phi / np.pi * 65535).astype(np.uint16)
        mvas_png(root / "input_azimuth_maps" / name, v, mask)
        values.append(v)
    return values


def check_loaded(root: Path, values: list[np.ndarray], K_expected: np.ndarray = K) -> None:
    sc = load_scene(root)
    assert sc.thermal is None and sc.visible.kind == "aolp_png" and sc.visible.stokes is None
    m = sc.visible
    assert m.n_views == len(CAMS) and (m.width, m.height) == (W, H)
    for got, ref, mask in zip(m.cameras, CAMS, m.masks):
        np.testing.assert_allclose(got.K, K_expected, atol=1e-9)
        np.testing.assert_allclose(got.R, ref.R, atol=1e-9)
        np.testing.assert_allclose(got.t, ref.t, atol=1e-9)
        np.testing.assert_array_equal(mask, sphere_view(ref)[0])
    oracle = np.mod(np.stack(values) * np.pi / 65535, np.pi).astype(np.float32)
    np.testing.assert_allclose(m.aolp, oracle, rtol=0, atol=1e-6)
    # the unit sphere of scale_mat holds the object, and not by far
    r, c = m.scale_mat[0, 0], m.scale_mat[:3, 3]
    assert np.linalg.norm(c) + R_SPHERE <= r < 2.5 * R_SPHERE
    assert not [p for p in validate_scene(root) if p.severity == "error"]


def test_aolp_png_kind_reads_value_times_pi_over_65535(tmp_path):
    root = write_scene(tmp_path / "s", make_scene(kind="aolp_png"))
    v = np.random.default_rng(4).integers(0, 65536, (12, 16)).astype(np.uint16)
    mask = np.zeros((12, 16), bool)
    mask[2:7, 3:9] = True
    mvas_png(root / "thermal/aolp/001.png", v, mask)
    (root / "thermal/masks/001.png").unlink()  # the alpha channel is the mask
    m = load_scene(root).thermal
    expected = np.mod(v.astype(np.float64) * np.pi / 65535, np.pi)
    np.testing.assert_allclose(m.aolp[1], expected, rtol=0, atol=1e-6)
    assert m.aolp.max() < np.pi and m.stokes is None
    np.testing.assert_array_equal(m.masks[1], mask)


def test_aolp_png_writer_quantises_as_mvas(tmp_path):
    sc = make_scene(kind="aolp_png")
    root = write_scene(tmp_path / "s", sc)
    raw = cv2.imread(str(root / "thermal/aolp/002.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.shape == (12, 16, 4)
    a = sc.thermal.aolp[2].astype(np.float64)
    np.testing.assert_array_equal(raw[..., 0], np.rint(a / np.pi * 65535) % 65536)
    np.testing.assert_array_equal(raw[..., 3] > 0, sc.thermal.masks[2])
    d = np.abs(load_scene(root).thermal.aolp - sc.thermal.aolp)
    assert np.minimum(d, np.pi - d).max() <= np.pi / 65535  # half a step, float32 rounding


def test_diligent_mv_folder_loads_as_is(tmp_path):
    root = tmp_path / "bearPNG"
    values = write_maps(root, [f"view_{i}.png" for i in range(1, 7)])
    calib = {}
    for i, c in enumerate(CAMS, start=1):
        calib[f"Rc_{i}"], calib[f"Tc_{i}"] = c.R, c.t[:, None]
    savemat(root / "Calib_Results.mat", calib)
    (root / "params.json").write_text(json.dumps({"K": K.tolist()}))
    check_loaded(root, values)
    del calib["Rc_4"]
    savemat(root / "Calib_Results.mat", calib)
    with pytest.raises(SceneError) as e:
        load_scene(root)
    assert e.value.path == root / "Calib_Results.mat" and "Rc_4" in e.value.fault


def colmap_bin(folder: Path, K_full, size, names, ids) -> None:
    """COLMAP's binary model as its documentation describes it (PINHOLE model)."""
    folder.mkdir(parents=True)
    fx, fy, cx, cy = K_full[0, 0], K_full[1, 1], K_full[0, 2], K_full[1, 2]
    cams = struct.pack("<Q", 1) + struct.pack("<iiQQ4d", 1, 1, *size, fx, fy, cx, cy)
    (folder / "cameras.bin").write_bytes(cams)
    out = struct.pack("<Q", len(names))
    for cam, name, iid in zip(CAMS, names, ids):
        x, y, z, w = Rotation.from_matrix(cam.R).as_quat()
        out += struct.pack("<i7di", iid, w, x, y, z, *cam.t, 1) + name.encode() + b"\x00"
        out += struct.pack("<Q", 2) + struct.pack("<ddqddq", 1.0, 2.0, -1, 3.0, 4.0, 7)
    (folder / "images.bin").write_bytes(out)


def colmap_txt(folder: Path, K_full, size, names, ids) -> None:
    folder.mkdir(parents=True)
    fx, fy, cx, cy = (float(K_full[i, j]) for i, j in ((0, 0), (1, 1), (0, 2), (1, 2)))
    (folder / "cameras.txt").write_text(
        f"# Camera list\n1 PINHOLE {size[0]} {size[1]} {fx!r} {fy!r} {cx!r} {cy!r}\n"
    )
    lines = ["# Image list with two lines of data per image:"]
    for cam, name, iid in zip(CAMS, names, ids):
        x, y, z, w = Rotation.from_matrix(cam.R).as_quat().tolist()
        t = " ".join(repr(float(v)) for v in cam.t)
        lines += [f"{iid} {w!r} {x!r} {y!r} {z!r} {t} 1 {name}", "1.0 2.0 -1"]
    (folder / "images.txt").write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("fmt", ["bin", "txt"])
@pytest.mark.parametrize("map_names", ["stem", "view_k"])
@pytest.mark.parametrize("factor", [1, 2])
def test_colmap_folder_loads_as_is(tmp_path, fmt, map_names, factor):
    root = tmp_path / "owl"
    names = [f"IMG_{k:04d}.JPG" for k in range(1, 7)]
    ids = [5, 2, 6, 1, 3, 4]  # COLMAP's ids need not follow the image order
    maps = [f"{Path(n).stem}.png" if map_names == "stem" else f"view_{k}.png"
            for k, n in enumerate(names, start=1)]  # fmt: skip
    values = write_maps(root, maps)
    K_full = K.copy()  # intrinsics of images `factor` times the maps' size
    K_full[:2, :2] *= factor
    K_full[:2, 2] = (K[:2, 2] + 0.5) * factor - 0.5
    writer = colmap_bin if fmt == "bin" else colmap_txt
    writer(root / "sparse" / "0", K_full, (W * factor, H * factor), names, ids)
    check_loaded(root, values)


def test_qvec_matches_scipy():
    q = np.random.default_rng(5).normal(size=(10, 4))
    for x in q:
        ref = Rotation.from_quat([x[1], x[2], x[3], x[0]]).as_matrix()
        np.testing.assert_allclose(qvec_to_rotmat(x), ref, atol=1e-12)


def test_mvas_folder_without_cameras_is_named(tmp_path):
    root = tmp_path / "obj"
    write_maps(root, ["view_1.png"])
    problems = validate_scene(root)
    assert [p.path for p in problems] == [root] and "Calib_Results.mat" in problems[0].fault


def test_mvas_folder_converts_to_a_scene_folder(tmp_path):
    root = tmp_path / "bearPNG"
    write_maps(root, [f"view_{i}.png" for i in range(1, 7)])
    calib = {}
    for i, c in enumerate(CAMS, start=1):
        calib[f"Rc_{i}"], calib[f"Tc_{i}"] = c.R, c.t[:, None]
    savemat(root / "Calib_Results.mat", calib)
    (root / "params.json").write_text(json.dumps({"K": K.tolist()}))
    src = load_scene(root)
    out = write_scene(tmp_path / "converted", src)
    back = load_scene(out).visible
    assert [p.severity for p in validate_scene(out)] == ["warning"]  # no thermal modality
    assert np.array_equal(back.aolp, src.visible.aolp)
    assert np.array_equal(back.masks, src.visible.masks)
    assert np.array_equal(back.scale_mat, src.visible.scale_mat)
