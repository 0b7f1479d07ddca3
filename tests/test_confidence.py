"""The GT-free confidence map (``tpmvs.recon.confidence``). Oracles: a sphere seen by a
turntable, whose visibility is the facing test alone (it is convex) and whose AoLP
maps are the closed form of ``tpmvs.recon.synthetic.sphere_scene``."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import trimesh

from tpmvs.recon.confidence import confidence_colors, vertex_confidence
from tpmvs.recon.config import preset
from tpmvs.recon.synthetic import sphere_scene
from tpmvs.recon.trainer import reconstruct

CENTER, RADIUS = np.array([0.01, -0.02, 0.03]), 0.05


@pytest.fixture(scope="module")
def scene():
    return sphere_scene(n_views=8, width=96, height=72, radius=RADIUS, center=tuple(CENTER))


def _sphere_mesh(radius=RADIUS):
    m = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    m.apply_translation(CENTER)
    return m


def _naive_support(mesh, cams, masks):
    """Σ sin²θ (θ: normal to optical axis) over the views whose camera the vertex faces
    and whose mask holds it."""
    out = np.zeros(len(mesh.vertices))
    for cam, mask in zip(cams, masks, strict=True):
        c = -cam.R.T @ cam.t
        for i, (p, n) in enumerate(zip(mesh.vertices, mesh.vertex_normals, strict=True)):
            to_c = c - p
            if n @ to_c <= 0:
                continue
            xc = cam.R @ p + cam.t
            u = int(np.rint(cam.K[0, 0] * xc[0] / xc[2] + cam.K[0, 2]))
            v = int(np.rint(cam.K[1, 1] * xc[1] / xc[2] + cam.K[1, 2]))
            if not (0 <= u < cam.width and 0 <= v < cam.height and mask[v, u]):
                continue
            cos = n @ cam.R[2]  # the optical axis: AoLP = azimuth of the camera-frame normal
            out[i] += 1 - cos**2
    return out


def test_support_is_the_sum_of_sin2_over_the_views_that_see_a_vertex(scene):
    mod = scene.thermal
    mesh = _sphere_mesh()
    conf = vertex_confidence(mesh, mod.cameras, mod.masks, mod.aolp)
    want = _naive_support(mesh, mod.cameras, mod.masks)
    np.testing.assert_allclose(conf["support"], want, atol=1e-9)
    weights = np.full(mod.masks.shape, 0.5)
    half = vertex_confidence(mesh, mod.cameras, mod.masks, mod.aolp, weights)
    np.testing.assert_allclose(half["support"], 0.5 * want, atol=1e-9)


def test_the_true_surface_agrees_with_its_aolp_and_a_turned_aolp_does_not(scene):
    mod = scene.thermal
    mesh = _sphere_mesh()
    conf = vertex_confidence(mesh, mod.cameras, mod.masks, mod.aolp)
    seen = conf["support"] > 1
    assert seen.mean() > 0.5
    assert np.nanmedian(conf["residual_deg"][seen]) < 2.0  # nearest-pixel lookup only
    turned = (mod.aolp + np.radians(30.0)) % np.pi
    off = vertex_confidence(mesh, mod.cameras, mod.masks, turned)
    np.testing.assert_allclose(np.nanmedian(off["residual_deg"][seen]), 30.0, atol=2.0)


def test_a_surface_no_view_sees_has_no_support_and_is_grey(scene):
    mod = scene.thermal
    mesh = _sphere_mesh()
    conf = vertex_confidence(mesh, mod.cameras, mod.masks, mod.aolp)
    bottom = mesh.vertex_normals[:, 2] < -0.9  # the ring looks down from 25°
    assert bottom.any()
    assert (conf["support"][bottom] == 0).all() and (conf["views"][bottom] == 0).all()
    assert np.isnan(conf["residual_deg"][bottom]).all()
    colors = confidence_colors(conf)
    assert (colors[bottom, :3] == 150).all()
    assert not (colors[conf["support"] > 1, :3] == 150).all(axis=1).any()


def test_reconstruct_writes_the_confidence_map(scene, tmp_path):
    cfg = preset("fast").replace(
        epochs=1, steps_per_epoch=4, batch_pixels=256, eikonal_points=128, mesh_resolution=32,
        normal_maps=False, progress=False, depth_every=4, reliability_noise=1e-3, device="cpu",
        cpu_threads=1, lambda_carve=0.0, lambda_points=0.0, mesh_hull_px=None,
        silhouette_components=False,
    )  # fmt: skip
    cfg.field.grid_options = {**cfg.field.grid_options, "max_res": 32}
    torch.manual_seed(0)
    res = reconstruct(scene, tmp_path, cfg)
    summary = json.loads((tmp_path / "confidence.json").read_text())
    assert summary == res.confidence
    assert 0 <= summary["weak_share"] <= 1 and 0 <= summary["residual_over_15deg_share"] <= 1
    assert (tmp_path / "confidence.png").stat().st_size > 0
    ply = trimesh.load(tmp_path / "confidence.ply", process=False)
    data = ply.metadata["_ply_raw"]["vertex"]["data"]
    mesh = trimesh.load(res.mesh_path, process=False)
    assert len(data["support"]) == len(mesh.vertices)
    assert {"support", "residual_deg", "views"} <= set(data.dtype.names)

    off = reconstruct(scene, tmp_path / "off", cfg.replace(confidence_map=False))
    assert off.confidence is None and not (tmp_path / "off" / "confidence.ply").exists()
    # meshed again without the map: the first mesh's map does not stay behind
    again = reconstruct(scene, tmp_path, cfg.replace(confidence_map=False), resume=True)
    assert again.confidence is None and not (tmp_path / "confidence.json").exists()


def test_the_report_shows_the_map_when_the_run_has_one(tmp_path):
    from tpmvs.evaluate.summary import _confidence_section

    run = tmp_path / "run"
    run.mkdir()
    assert _confidence_section(run, tmp_path) == ""
    (run / "confidence.png").write_bytes(b"\x89PNG")
    (run / "confidence.json").write_text('{"weak_share": 0.09, "residual_over_15deg_share": 0.031}')
    html = _confidence_section(run, tmp_path)
    assert "9.0 %" in html and "3.1 %" in html and 'src="run/confidence.png"' in html
    (run / "confidence.json").write_text("{not json")
    assert _confidence_section(run, tmp_path) == ""
