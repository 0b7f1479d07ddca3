"""Per-region diagnostics (tpmvs.evaluate.regions) against closed forms on spheres."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from tpmvs.evaluate.regions import (
    region_metrics,
    vertex_curvature,
    views_seeing,
    write_error_ply,
)
from tpmvs.geometry import turntable_cameras

K = np.array([[300.0, 0, 79.5], [0, 300.0, 63.5], [0, 0, 1]])


def _sphere(r: float, sub: int = 3) -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=sub, radius=r)


def test_curvature_of_a_sphere_is_one_over_r():
    sphere = _sphere(0.7, 4)
    assert np.allclose(vertex_curvature(sphere), 1 / 0.7, rtol=0.02)  # area-weighted normals
    sphere.vertex_normals = sphere.vertices / 0.7
    # the chord ratio |n_a - n_b| / |x_a - x_b| is exactly 1/r for radial normals
    assert np.allclose(vertex_curvature(sphere), 1 / 0.7, rtol=1e-9)
    plane = trimesh.creation.box((1, 1, 0.01))
    top = plane.vertices[:, 2] > 0
    assert vertex_curvature(plane)[top].min() >= 0


@pytest.mark.parametrize("delta", [0.01, -0.01])
def test_offset_sphere_gives_the_known_signed_error(delta):
    gt, pred = _sphere(0.5, 4), _sphere(0.5 + delta, 5)
    cams = turntable_cameras(8, 3.0, 20.0, K, 160, 128)
    m, vertex = region_metrics(pred, gt, cams, n_points=4000)
    # the pred icosphere's faces lie inside its circumsphere by < 0.5 mm at r = 0.5
    assert np.allclose(vertex["error"], delta, atol=6e-4)
    diag = float(np.linalg.norm(gt.bounds[1] - gt.bounds[0]))
    assert m["signed_mean_pct"] == pytest.approx(100 * delta / diag, abs=0.05)
    assert m["chamfer_all_rel"] == pytest.approx(abs(delta) / diag, rel=0.08)
    for band in m["by_height"]:
        assert band["signed_pct"] == pytest.approx(100 * delta / diag, abs=0.05)


def test_views_seeing_matches_the_closed_form_on_a_sphere():
    r = 0.5
    gt = _sphere(r, 4)
    cams = turntable_cameras(6, 2.5, 30.0, K, 160, 128)
    rng = np.random.default_rng(0)
    n = rng.normal(size=(3000, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    p = r * n * 1.0001
    got = views_seeing(p, n, gt, cams)
    centres = np.stack([-c.R.T @ c.t for c in cams])
    # convex: p = r n is seen from C exactly when n . C > r (and it is in the frame)
    want = ((n @ centres.T) > r).sum(1)
    assert (got == want).mean() > 0.99


def test_a_hemisphere_no_camera_sees_is_reported_unobserved():
    gt = _sphere(0.5, 4)
    # far cameras looking straight down from just off the +z axis: they see z > 0 only
    far = K.copy()
    far[0, 0] = far[1, 1] = 6000.0
    cams = turntable_cameras(4, 500.0, 89.0, far, 160, 128)
    pred = gt.copy()
    low = pred.vertices[:, 2] < -1e-9
    pred.vertices[low] *= 1.1  # a wrong underside, where nothing was seen
    m, vertex = region_metrics(pred, gt, cams, n_points=6000)
    assert m["unobserved_share"] == pytest.approx(0.5, abs=0.03)
    assert m["by_views"][0]["area_share"] == pytest.approx(0.5, abs=0.03)
    assert np.all(vertex["views"][gt.vertices[:, 2] < -0.05] == 0)
    assert np.all(vertex["views"][gt.vertices[:, 2] > 0.05] > 0)
    # the error is all on the unseen half
    assert m["chamfer_observed_rel"] < 0.2 * m["chamfer_all_rel"]
    assert m["by_height"][0]["completeness_pct"] > 10 * m["by_height"][-1]["completeness_pct"]


def test_error_ply_round_trips_through_trimesh(tmp_path):
    gt = _sphere(0.5, 2)
    vertex = {
        "error": np.linspace(-0.01, 0.01, len(gt.vertices)),
        "views": np.arange(len(gt.vertices)) % 5,
    }
    path = write_error_ply(tmp_path / "e.ply", gt, vertex, vmax=0.01)
    back = trimesh.load(path, process=False)
    data = back.metadata["_ply_raw"]["vertex"]["data"]
    assert np.allclose(data["error"], vertex["error"])
    assert np.array_equal(data["views"], vertex["views"])
    assert np.allclose(back.vertices, gt.vertices)
    assert len(back.visual.vertex_colors) == len(gt.vertices)


def test_curvature_merges_vertices_split_at_seams():
    sphere = _sphere(0.7, 3)
    split = trimesh.Trimesh(
        sphere.triangles.reshape(-1, 3),
        np.arange(3 * len(sphere.faces)).reshape(-1, 3),
        process=False,
    )
    k = vertex_curvature(split)  # one vertex per face corner, as in an OBJ with UV seams
    np.testing.assert_allclose(k, vertex_curvature(sphere)[sphere.faces.reshape(-1)], rtol=1e-9)


def test_a_finer_render_camera_keeps_the_pixel_centre_convention():
    """``_finer(cam, k)``: a world point at pixel ``u`` lands at ``k (u + ½) − ½``
    (pixel centres at integers, SPEC §1), and the image is ``k`` times larger."""
    from tpmvs.evaluate.regions import _finer
    from tpmvs.geometry import project

    K = np.array([[300.0, 0, 159.5], [0, 300.0, 127.5], [0, 0, 1]])
    cam = turntable_cameras(1, 0.5, 20.0, K, 320, 256)[0]
    x = np.array([[0.01, -0.02, 0.015], [0.0, 0.0, 0.0]])
    for k in (1, 2, 3):
        fine = _finer(cam, k)
        assert (fine.width, fine.height) == (320 * k, 256 * k)
        uv, _ = project(x, cam.K, cam.R, cam.t)
        uv_k, _ = project(x, fine.K, fine.R, fine.t)
        np.testing.assert_allclose(uv_k, k * (uv + 0.5) - 0.5, atol=1e-9)
