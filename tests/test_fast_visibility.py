"""Depth-map visibility against closed-form visibility and against the traced
(shadow-ray) visibility, on analytic spheres."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tpmvs.errors import InputError
from tpmvs.fields.base import SDFField
from tpmvs.geometry import turntable_cameras
from tpmvs.render import ViewSet, visibility
from tpmvs.render.depth_visibility import (
    DepthVisibility,
    depth_visibility,
    render_depth_maps,
    scale_intrinsics,
)

SPHERES = [((0.0, 0.0, 0.0), 0.45), ((0.35, 0.35, 0.3), 0.22)]  # one occludes the other


class TwoSpheres(SDFField):
    """Union of the spheres of ``SPHERES`` (exact SDF outside, correct sign)."""

    def sdf_and_feature(self, x):
        d = [torch.linalg.norm(x - x.new_tensor(c), dim=-1) - r for c, r in SPHERES]
        return torch.minimum(*d), x.new_zeros(len(x), 0)


def _ray_hits_spheres(o: np.ndarray, d: np.ndarray, t_max: np.ndarray) -> np.ndarray:
    """Closed form: does the segment ``o + t d``, ``0 < t < t_max``, meet a sphere?"""
    hit = np.zeros(len(o), bool)
    for c, r in SPHERES:
        oc = o - np.asarray(c)
        b = (oc * d).sum(-1)
        disc = b * b - ((oc * oc).sum(-1) - r * r)
        root = np.sqrt(np.clip(disc, 0, None))
        t0, t1 = -b - root, -b + root
        hit |= (disc > 0) & (t1 > 1e-6) & (t0 < t_max)
    return hit


def _views(n_views=8, width=160, height=128) -> ViewSet:
    K = np.array([[200.0, 0, (width - 1) / 2], [0, 200.0, (height - 1) / 2], [0, 0, 1]])
    cams = turntable_cameras(n_views, 3.0, 25.0, K, width, height)
    R = np.stack([c.R for c in cams])
    t = np.stack([c.t for c in cams])
    centers = np.stack([c.center for c in cams])
    # masks in closed form: the pixel's ray meets a sphere
    uv = np.stack(np.meshgrid(np.arange(width), np.arange(height)), -1).reshape(-1, 2)
    h = np.concatenate([uv, np.ones((len(uv), 1))], 1)
    masks = []
    for c in cams:
        dirs = (c.R.T @ np.linalg.inv(K) @ h.T).T
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        o = np.broadcast_to(c.center, dirs.shape)
        masks.append(_ray_hits_spheres(o, dirs, np.full(len(o), 10.0)).reshape(height, width))

    def T(a):
        return torch.tensor(np.asarray(a), dtype=torch.float64)

    Ks = np.broadcast_to(K, (n_views, 3, 3))
    return ViewSet(T(Ks), T(np.linalg.inv(Ks)), T(R), T(t), T(centers),
                   torch.as_tensor(np.stack(masks)), width, height, 1.0, np.zeros(3))  # fmt: skip


def _surface_points(n=3000, seed=0):
    rng = np.random.default_rng(seed)
    pts, nrm = [], []
    for c, r in SPHERES:
        v = rng.standard_normal((n, 3))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        pts.append(np.asarray(c) + r * v)
        nrm.append(v)
    p, nn = np.concatenate(pts), np.concatenate(nrm)
    outside = np.all([np.linalg.norm(p - c, axis=1) >= r - 1e-9 for c, r in SPHERES], axis=0)
    return p[outside], nn[outside]


def _closed_form_visibility(p, n, views):
    """Facing the camera, and nothing between the point and the camera centre."""
    C = views.centers.numpy()
    to_cam = C[None] - p[:, None]
    dist = np.linalg.norm(to_cam, axis=-1)
    dirs = to_cam / dist[..., None]
    facing = (dirs * n[:, None]).sum(-1)
    o = (p[:, None] + 1e-6 * n[:, None]).repeat(len(C), 1).reshape(-1, 3)
    blocked = _ray_hits_spheres(o, dirs.reshape(-1, 3), dist.reshape(-1)).reshape(dist.shape)
    return (facing > 0) & ~blocked, facing


@pytest.fixture(scope="module")
def scene():
    views = _views()
    p, n = _surface_points()
    truth, facing = _closed_form_visibility(p, n, views)
    return views, torch.as_tensor(p), torch.as_tensor(n), truth, facing


def test_depth_maps_match_closed_form_depth(scene):
    views, *_ = scene
    maps = render_depth_maps(TwoSpheres(), views, factor=2)
    # closed-form depth at a few pixels of view 0: first sphere hit along the ray
    Ks = maps.K[0].numpy()
    R, C = views.R[0].numpy(), views.centers[0].numpy()
    vv, uu = np.nonzero(np.isfinite(maps.depth[0].numpy()))
    d_cam = (np.linalg.inv(Ks) @ np.stack([uu, vv, np.ones_like(uu)]).astype(float)).T
    dirs = (R.T @ d_cam.T).T
    norm = np.linalg.norm(dirs, axis=1)
    t_best = np.full(len(uu), np.inf)
    for c, r in SPHERES:
        oc = C - np.asarray(c)
        b = (oc * dirs / norm[:, None]).sum(-1)
        disc = b * b - ((oc * oc).sum() - r * r)
        t0 = -b - np.sqrt(np.clip(disc, 0, None))
        t_best = np.where((disc > 0) & (t0 < t_best), t0, t_best)
    ok = np.isfinite(t_best)
    assert ok.mean() > 0.97  # the rest are rim pixels whose centre just misses
    np.testing.assert_allclose(maps.depth[0].numpy()[vv, uu][ok], (t_best / norm)[ok], atol=2e-3)


@pytest.mark.parametrize(("factor", "min_agree"), [(1, 0.998), (2, 0.996)])
def test_depth_visibility_agrees_with_closed_form_and_traced(scene, factor, min_agree):
    views, p, n, truth, facing = scene
    field = TwoSpheres()
    vis_depth = DepthVisibility(views, factor=factor)
    vis_depth.refresh(field)
    got = vis_depth(p, n).numpy()
    traced = visibility(field, p, n, views).numpy()
    in_view = _in_mask(p, views)
    clear = np.abs(facing) > 0.05  # away from the terminator, where both are ambiguous
    sel = in_view & clear
    truth_m = truth & in_view
    assert (traced[sel] == truth_m[sel]).mean() > 0.997  # the reference itself
    assert (got[sel] == truth_m[sel]).mean() > min_agree
    assert (got[sel] == traced[sel]).mean() > min_agree - 0.002
    # the occluding sphere really hides part of the other one from some view
    assert ((facing > 0.05) & in_view & ~truth_m).sum() > 50


def _in_mask(p, views):
    from tpmvs.render import project_to_views

    return project_to_views(torch.as_tensor(p), views).in_view.numpy()


def test_scale_intrinsics_keeps_pixel_centres():
    K = torch.tensor([[100.0, 0, 79.5], [0, 100.0, 63.5], [0, 0, 1]], dtype=torch.float64)
    Ks = scale_intrinsics(K, 4)
    x = torch.tensor([0.1, -0.2, 1.0], dtype=torch.float64)
    u_full = (K @ x)[:2]
    u_small = (Ks @ x)[:2]
    torch.testing.assert_close(u_small, (u_full + 0.5) / 4 - 0.5)


def test_refresh_schedule_and_errors(scene):
    views, p, n, *_ = scene
    dv = DepthVisibility(views, every=10, factor=4)
    with pytest.raises(InputError, match="refresh"):
        dv(p)
    assert dv.maybe_refresh(TwoSpheres(), 0)
    assert not dv.maybe_refresh(TwoSpheres(), 9)
    assert dv.maybe_refresh(TwoSpheres(), 10) and dv.n_refreshes == 2
    with pytest.raises(InputError, match="every"):
        DepthVisibility(views, every=0)
    with pytest.raises(InputError, match="points"):
        depth_visibility(p[:, :2], views, dv.maps)
