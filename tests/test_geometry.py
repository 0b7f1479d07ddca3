"""Pins the camera conventions of SPEC §1 with OpenCV as an independent oracle."""

import cv2
import numpy as np
import pytest
import torch

from tpmvs.errors import InputError
from tpmvs.geometry import (
    Camera,
    bounding_sphere_scale_mat,
    camera_center,
    compose_world_mat,
    decompose_world_mat,
    look_at,
    normal_azimuth,
    pixel_grid,
    pixel_rays,
    project,
    turntable_cameras,
    zenith_angle,
)

K = np.array([[1250.0, 0.0, 159.5], [0.0, 1250.0, 127.5], [0.0, 0.0, 1.0]])


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q * np.sign(np.linalg.det(q))


def test_project_matches_opencv():
    rng = np.random.default_rng(0)
    R = random_rotation(rng)
    t = np.array([0.01, -0.02, 0.6])
    x = rng.normal(scale=0.05, size=(50, 3))
    uv, depth = project(x, K, R, t)
    rvec, _ = cv2.Rodrigues(R)
    ref, _ = cv2.projectPoints(x, rvec, t, K, None)
    np.testing.assert_allclose(uv, ref[:, 0], atol=1e-9)
    np.testing.assert_allclose(depth, (x @ R.T + t)[:, 2], atol=1e-12)


def test_world_mat_round_trip_and_opencv_decomposition():
    rng = np.random.default_rng(1)
    R, t = random_rotation(rng), rng.normal(size=3)
    P = compose_world_mat(K, R, t)
    K2, R2, t2 = decompose_world_mat(P)
    np.testing.assert_allclose(K2, K, atol=1e-9)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(t2, t, atol=1e-9)
    # A projection known only up to a (negative) scale decomposes to the same camera.
    K3, R3, _ = decompose_world_mat(-3.0 * P)
    np.testing.assert_allclose(R3, R, atol=1e-12)
    Kcv, Rcv, ccv = cv2.decomposeProjectionMatrix(P[:3])[:3]
    np.testing.assert_allclose(Rcv, R, atol=1e-9)
    np.testing.assert_allclose(ccv[:3, 0] / ccv[3, 0], camera_center(R, t), atol=1e-9)


@pytest.mark.parametrize(
    "bad, fault",
    [(np.zeros((4, 4)), "singular"), (np.full((4, 4), np.nan), "NaN"), (np.eye(3), "shape")],
)
def test_decompose_rejects_non_cameras(bad, fault):
    with pytest.raises(InputError, match=fault):
        decompose_world_mat(bad)


def test_pixel_centres_and_rays():
    grid = pixel_grid(4, 3)
    assert grid.shape == (3, 4, 2)
    assert tuple(grid[2, 1]) == (1.0, 2.0)  # (u, v) = (column, row)
    rng = np.random.default_rng(2)
    R, t = random_rotation(rng), np.array([0.0, 0.0, 1.0])
    x = rng.normal(scale=0.1, size=(20, 3))
    uv, depth = project(x, K, R, t)
    o, d = pixel_rays(uv, K, R, t)
    # The ray through the projected pixel passes through the point, at distance |x - o|.
    np.testing.assert_allclose(o + d * np.linalg.norm(x - o, axis=1, keepdims=True), x, atol=1e-9)
    # Same numbers in torch, same kind back.
    ot, dt = pixel_rays(torch.tensor(uv), torch.tensor(K), torch.tensor(R), torch.tensor(t))
    assert isinstance(dt, torch.Tensor)
    np.testing.assert_allclose(dt.numpy(), d, atol=1e-12)


def test_look_at_is_opencv_frame():
    R, t = look_at(eye=(0.0, -1.0, 0.0), target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0))
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    uv, depth = project(np.zeros(3), K, R, t)
    np.testing.assert_allclose(uv, [K[0, 2], K[1, 2]], atol=1e-12)  # target at the centre
    assert depth == pytest.approx(1.0)  # z forward
    uv_up, _ = project(np.array([0.0, 0.0, 0.1]), K, R, t)
    assert uv_up[1] < K[1, 2]  # world up is image up: smaller v (y down)
    uv_right, _ = project(np.array([0.1, 0.0, 0.0]), K, R, t)
    assert uv_right[0] > K[0, 2]  # seen from -y looking at +y, world +x is to the right


def test_turntable_cameras():
    cams = turntable_cameras(8, distance=0.5, elevation_deg=30.0, K=K, width=320, height=256)
    assert len(cams) == 8
    for c in cams:
        assert isinstance(c, Camera)
        assert np.linalg.norm(c.center) == pytest.approx(0.5)
        assert np.degrees(np.arcsin(c.center[2] / 0.5)) == pytest.approx(30.0)
        uv, _ = project(np.zeros(3), c.K, c.R, c.t)
        np.testing.assert_allclose(uv, [159.5, 127.5], atol=1e-9)
    az = [np.arctan2(c.center[1], c.center[0]) for c in cams]
    np.testing.assert_allclose(np.diff(np.unwrap(az)), 2 * np.pi / 8, atol=1e-12)
    with pytest.raises(InputError, match="n_views"):
        turntable_cameras(0, 0.5, 0.0, K, 320, 256)


def test_bounding_sphere_scale_mat_holds_points():
    pts = np.random.default_rng(3).uniform(-0.3, 0.7, size=(100, 3))
    S = bounding_sphere_scale_mat(pts)
    xn = (np.linalg.inv(S) @ np.c_[pts, np.ones(len(pts))].T).T[:, :3]
    assert np.linalg.norm(xn, axis=1).max() < 1.0
    assert np.linalg.norm(xn, axis=1).max() > 0.85


def test_normal_azimuth_and_zenith():
    # A normal pointing to image right has φ = 0; down the image (+v) φ = π/2; φ is mod π.
    n = np.array([[1.0, 0, -1], [0, 1.0, -1], [-1.0, 0, -1], [1.0, -1.0, 0]])
    np.testing.assert_allclose(normal_azimuth(n), [0.0, np.pi / 2, 0.0, 3 * np.pi / 4], atol=1e-12)
    th = zenith_angle(np.array([[0.0, 0.0, 1.0]]), np.zeros((1, 3)), np.array([0.0, 1.0, 1.0]))
    np.testing.assert_allclose(th, [np.pi / 4])
