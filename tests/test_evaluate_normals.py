"""Normal maps by ray casting and normal angular error, against closed forms;
``evaluate_run`` and ``tpmvs evaluate`` end to end on a tiny written scene."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from tpmvs.cli.main import main
from tpmvs.data.io import write_scene
from tpmvs.data.types import GroundTruth, Modality, Scene
from tpmvs.errors import InputError
from tpmvs.evaluate import (
    evaluate_run,
    normal_error,
    render_normal_map,
    render_normal_maps,
)
from tpmvs.geometry import bounding_sphere_scale_mat, pixel_grid, pixel_rays, turntable_cameras


def cameras(n: int = 4, w: int = 64, h: int = 48, elevation: float = 20.0, dist: float = 4.0):
    K = np.array([[70.0, 0, (w - 1) / 2], [0, 70.0, (h - 1) / 2], [0, 0, 1]])
    return turntable_cameras(n, dist, elevation, K, w, h)


def blob() -> trimesh.Trimesh:
    m = trimesh.creation.icosphere(subdivisions=4)
    v = m.vertices
    r = 1 + 0.15 * np.sin(2 * v[:, 0] + 1) * np.cos(3 * v[:, 1]) + 0.1 * v[:, 2] ** 3
    return trimesh.Trimesh(v * (r[:, None] * [1.3, 1.0, 0.8]), m.faces, process=False)


def test_sphere_normals_match_ray_sphere_closed_form():
    cam = cameras(1, 80, 60)[0]
    c, r = np.array([0.1, -0.05, 0.0]), 0.9
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=r)
    mesh.apply_translation(c)
    n_map, depth = render_normal_map(mesh, cam)
    # closed form: |o + s d - c| = r, first root; normal (x - c) / r
    o, d = pixel_rays(pixel_grid(80, 60), cam.K, cam.R, cam.t)
    oc = o - c
    b = (oc * d).sum(-1)
    disc = b**2 - ((oc * oc).sum(-1) - r**2)
    hit = disc > 0
    s = -b - np.sqrt(np.where(hit, disc, 0))
    n_ref = np.where(hit[..., None], (o + s[..., None] * d - c) / r, np.nan)
    res = normal_error(n_map[None], n_ref[None])
    assert res.coverage > 0.97  # the inscribed mesh loses a sliver at the rim
    assert res.mae_deg < 0.3 and res.median_deg < 0.1
    # depth, away from the grazing rim where the facets' sagitta is magnified
    facing = hit & (np.nan_to_num(-(n_ref * d).sum(-1)) > 0.3) & np.isfinite(depth)
    np.testing.assert_allclose(depth[facing], s[facing], atol=1e-3)


def test_normal_error_of_rotated_normals_is_the_angle():
    rng = np.random.default_rng(0)
    gt = rng.normal(size=(2, 5, 6, 3))
    gt /= np.linalg.norm(gt, axis=-1, keepdims=True)
    axis = np.cross(gt, rng.normal(size=3))  # perpendicular to each normal
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    pred = Rotation.from_rotvec(np.deg2rad(12.5) * axis.reshape(-1, 3)).apply(gt.reshape(-1, 3))
    pred = pred.reshape(gt.shape)
    gt[0, 0, 0] = np.nan  # off the object in GT
    pred[1, 2, :] = np.nan  # prediction misses a row
    res = normal_error(pred, gt)
    np.testing.assert_allclose(res.error_deg[np.isfinite(res.error_deg)], 12.5, atol=1e-6)
    assert res.n_pixels == 60 - 1 - 6
    assert res.coverage == pytest.approx(53 / 59)
    assert np.isnan(res.error_deg[1, 2]).all()
    with pytest.raises(InputError, match="pred_normals"):
        normal_error(pred[:1], gt)


def test_rotated_box_error_is_the_rotation_angle():
    # Horizontal cameras see only the side faces, whose normals are horizontal:
    # turning the box by a about z turns every visible normal by a.
    box = trimesh.creation.box(extents=(1.2, 0.8, 1.0))
    turned = box.copy()
    turned.apply_transform(trimesh.transformations.rotation_matrix(np.deg2rad(10.0), [0, 0, 1]))
    cams = cameras(6, elevation=0.0)
    gt = render_normal_maps(box, cams, smooth=False)
    assert np.nanmax(np.abs(gt[..., 2])) < 1e-6
    res = normal_error(render_normal_maps(turned, cams, smooth=False), gt)
    assert res.median_deg == pytest.approx(10.0, abs=1e-3)
    self_res = normal_error(gt, gt)
    assert self_res.mae_deg < 1e-4 and self_res.coverage == 1.0


def write_blob_scene(path, mesh, cams):
    normals = render_normal_maps(mesh, cams)
    masks = np.isfinite(normals).all(-1)
    stokes = np.zeros((*masks.shape, 3), np.float32)
    stokes[..., 0] = 1.0
    sm = bounding_sphere_scale_mat(mesh.vertices)
    mod = Modality("thermal", cams, sm, masks, stokes=stokes, kind="stokes")
    scene = Scene(path, {"units": "m"}, mod, gt=GroundTruth(thermal_normals=normals))
    return write_scene(path, scene, gt_mesh=mesh)


@pytest.fixture(scope="module")
def blob_scene(tmp_path_factory):
    root = tmp_path_factory.mktemp("evalscene")
    return write_blob_scene(root / "scene", blob(), cameras(4))


def test_evaluate_run_gt_against_itself_and_rotated(blob_scene, tmp_path):
    gt = blob()
    out = tmp_path / "same"
    out.mkdir()
    gt.export(out / "mesh.ply")
    m = evaluate_run(out, blob_scene, align="none", n_points=5000, progress=False)
    assert m["chamfer"] < 1e-9 and m["fscore"] == 1.0
    assert m["normal_mae_deg"] < 0.05 and m["coverage"] > 0.999
    on_disk = json.loads((out / "metrics.json").read_text())
    assert on_disk["alignment"]["kind"] == "none" and on_disk["chamfer"] == m["chamfer"]
    assert len(list((out / "eval").glob("normal_error_*.png"))) == 4

    turned = gt.copy()
    R = Rotation.from_rotvec(
        np.deg2rad(8.0) * np.array([0.3, -0.5, 0.8]) / np.sqrt(0.98)
    ).as_matrix()
    turned.vertices = turned.vertices @ R.T + [0.02, 0.0, -0.03]
    rot = tmp_path / "rot"
    rot.mkdir()
    turned.export(rot / "mesh.ply")
    raw = evaluate_run(rot, blob_scene, align="none", n_points=5000, error_maps=False)
    fixed = evaluate_run(rot, blob_scene, align="icp", n_points=5000, error_maps=False)
    assert raw["normal_mae_deg"] > 3.0 and raw["chamfer_rel"] > 5e-3
    assert fixed["alignment"]["rotation_deg"] == pytest.approx(8.0, abs=0.05)
    assert fixed["normal_mae_deg"] < 0.2 and fixed["chamfer_rel"] < 1e-4


def test_cli_evaluate(blob_scene, tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    blob().export(out / "mesh.ply")
    assert main(["evaluate", str(out), str(blob_scene), "--points", "2000", "--no-maps"]) == 0
    assert "chamfer" in capsys.readouterr().out
    assert json.loads((out / "metrics.json").read_text())["alignment"]["kind"] == "icp"
    assert main(["evaluate", str(tmp_path / "nothing"), str(blob_scene)]) == 1
    assert "mesh.ply: mesh file not found" in capsys.readouterr().err
