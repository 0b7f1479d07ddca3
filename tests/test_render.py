"""Tracer, differentiable surface points (gradcheck), visibility, views, normal maps."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tpmvs.fields import AnalyticSphere, SDFField
from tpmvs.geometry import pixel_rays, project
from tpmvs.recon.synthetic import sphere_scene
from tpmvs.render import (
    TraceConfig,
    ViewSet,
    differentiable_surface_points,
    project_to_views,
    render_normal_maps,
    sphere_chord,
    trace_rays,
    visibility,
)

D = torch.float64


def _rays(n: int, seed: int = 0):
    """Rays from a shell of radius 2.5 aimed near the origin."""
    g = torch.Generator().manual_seed(seed)
    o = torch.nn.functional.normalize(torch.randn(n, 3, generator=g, dtype=D), dim=1) * 2.5
    target = (torch.rand(n, 3, generator=g, dtype=D) - 0.5) * 1.2
    return o, torch.nn.functional.normalize(target - o, dim=1)


def _sphere_hit(o, d, c, r):
    """Closed-form first intersection with the sphere (c, r)."""
    oc = o - c
    b = (oc * d).sum(1)
    disc = b * b - ((oc * oc).sum(1) - r * r)
    return disc > 0, -b - disc.clamp_min(0).sqrt()


class Scaled(SDFField):
    """``k · (‖x‖ − r)``: not a distance; forces overshoot (k > 1) or slow marching."""

    def __init__(self, k: float, r: float = 0.5) -> None:
        super().__init__()
        self.k, self.r = k, r

    def sdf_and_feature(self, x):
        return self.k * (x.norm(dim=1) - self.r), x.new_zeros((x.shape[0], 0))


def test_sphere_chord_closed_form():
    o = torch.tensor([[0, 0, -3.0], [0, 2.0, -3.0], [0, 0, 0.0]], dtype=D)
    d = torch.tensor([[0, 0, 1.0], [0, 0, 1.0], [1.0, 0, 0]], dtype=D)
    t0, t1, inside, tc = sphere_chord(o, d)
    assert inside.tolist() == [True, False, True]
    torch.testing.assert_close(t0[[0, 2]], torch.tensor([2.0, 0.0], dtype=D))
    torch.testing.assert_close(t1[[0, 2]], torch.tensor([4.0, 1.0], dtype=D))
    assert float(tc[1]) == 3.0


@pytest.mark.parametrize("k", [1.0, 1.6, 0.3])
def test_trace_matches_closed_form_sphere(k):
    o, d = _rays(400)
    field = Scaled(k)
    hits = trace_rays(field, o, d, TraceConfig(n_steps=40, n_samples=64, eps=1e-7))
    ref_hit, ref_t = _sphere_hit(o, d, torch.zeros(3, dtype=D), 0.5)
    graze = (o + (-(o * d).sum(1, keepdim=True)) * d).norm(dim=1)
    clear = (graze - 0.5).abs() > 1e-3  # leave out rays that only graze the sphere
    assert torch.equal(hits.hit[clear], ref_hit[clear])
    h = ref_hit & clear
    assert float((hits.t[h] - ref_t[h]).abs().max()) < 1e-5


def test_min_sdf_points():
    o, d = _rays(300, seed=1)
    hits = trace_rays(AnalyticSphere(0.5), o, d, need_min=torch.ones(300, dtype=torch.bool))
    closest = o + (-(o * d).sum(1, keepdim=True)) * d  # minimum of ‖x‖ along each ray
    # misses: the smallest SDF met while marching; marching slows down near the
    # surface, so it is close to the true minimum where that matters (f* ≈ 0)
    f_miss = hits.min_points[~hits.hit].norm(dim=1) - 0.5
    f_true = closest[~hits.hit].norm(dim=1) - 0.5
    assert bool((f_miss >= f_true - 1e-9).all())
    assert bool((f_miss - f_true <= 0.1 * f_true + 1e-4).all())
    near = f_true < 0.05
    assert near.sum() > 5 and float((f_miss - f_true)[near].max()) < 2e-3
    # hits asked for it: the deepest sample of the chord (64 samples of a ≤ 2 chord)
    f_hit = hits.min_points[hits.hit].norm(dim=1) - 0.5
    assert float((f_hit - (closest[hits.hit].norm(dim=1) - 0.5)).max()) < 2.0 / 63
    assert bool((f_hit < 0).all())


class FunctionalSphere(SDFField):
    """Sphere SDF whose centre and radius are plain tensors (the θ of gradcheck)."""

    def __init__(self, c: torch.Tensor, r: torch.Tensor) -> None:
        super().__init__()
        self.c, self.r = c, r

    def sdf_and_feature(self, x):
        return (x - self.c).norm(dim=1) - self.r, x.new_zeros((x.shape[0], 0))


def test_surface_points_gradcheck_sphere():
    """x(θ) of the IDR formula has the derivative of the exact intersection x*(θ)."""
    c0 = torch.tensor([0.05, -0.02, 0.03], dtype=D)
    r0 = torch.tensor(0.45, dtype=D)
    o, d = _rays(8, seed=2)
    ok, _ = _sphere_hit(o, d, c0, r0)
    o, d = o[ok][:3], d[ok][:3]

    def surface(c, r):
        # x0 = exact hit at the current θ (value); gradient only via the formula
        _, t = _sphere_hit(o, d, c.detach(), r.detach())
        return differentiable_surface_points(FunctionalSphere(c, r), o + t[:, None] * d, d)

    c = c0.clone().requires_grad_(True)
    r = r0.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(surface, (c, r), eps=1e-6, atol=1e-6)


def test_surface_points_value_and_mlp_gradient():
    """For an MLP: value unchanged, d x/dθ equals finite differences of re-tracing."""
    from tpmvs.fields import MLPSDF, FieldConfig

    torch.manual_seed(3)
    field = MLPSDF(FieldConfig(width=16, depth=4, skip_in=(2,), n_freqs=1)).double()
    o, d = _rays(40, seed=4)
    cfg = TraceConfig(n_steps=200, eps=1e-12, n_secant=40)
    hits = trace_rays(field, o, d, cfg)
    i = int(hits.hit.nonzero()[0])
    o, d = o[i : i + 1], d[i : i + 1]
    x0 = hits.points[i : i + 1]
    x = differentiable_surface_points(field, x0, d)
    assert torch.equal(x.detach(), x0)
    p = field.layers[-1].bias
    (gx,) = torch.autograd.grad(x.sum(), p)
    h = 1e-5
    with torch.no_grad():
        p += h
        xp = trace_rays(field, o, d, cfg).points
        p -= 2 * h
        xm = trace_rays(field, o, d, cfg).points
        p += h
    fd = ((xp - xm) / (2 * h)).sum()
    torch.testing.assert_close(gx, fd.reshape(gx.shape), atol=1e-5, rtol=1e-4)


def _scene_views(n_views=8):
    scene = sphere_scene(n_views=n_views, width=64, height=48)
    mod = scene.thermal
    mod.masks[:] = True  # test the tracing, not the mask test
    return scene, ViewSet.from_modality(mod, dtype=D)


def test_viewset_matches_geometry_rays_and_projection():
    scene, views = _scene_views()
    cam = scene.thermal.cameras[3]
    uv = np.array([[5.0, 7.0], [40.0, 30.0]])
    o_w, d_w = pixel_rays(uv, cam.K, cam.R, cam.t)
    o_n, d_n = views.rays(torch.tensor([3, 3]), torch.tensor(uv))
    s, c = views.scale, views.offset
    np.testing.assert_allclose(o_n.numpy() * s + c, o_w, atol=1e-12)
    np.testing.assert_allclose(d_n.numpy(), d_w, atol=1e-12)
    x_n = torch.tensor([[0.1, 0.2, -0.3]], dtype=D)
    uv_ref, _ = project(x_n.numpy()[0] * s + c, cam.K, cam.R, cam.t)
    np.testing.assert_allclose(views.project(x_n)[0][0, 3].numpy(), uv_ref, atol=1e-9)


def test_visibility_front_back_and_occluder():
    scene, views = _scene_views()
    field = AnalyticSphere(0.55).double()
    cam = views.centers[0]
    n_front = torch.nn.functional.normalize(cam, dim=0)
    pts = torch.stack([0.55 * n_front, -0.55 * n_front])
    vis = visibility(field, pts, torch.stack([n_front, -n_front]), views)
    assert bool(vis[0, 0]) and not bool(vis[1, 0])  # the point behind the object is unseen

    # a facing point hidden behind a second sphere between it and the camera
    class Two(SDFField):
        def sdf_and_feature(self, x):
            a = (x - 0.6 * n_front).norm(dim=1) - 0.15
            b = (x + 0.3 * n_front).norm(dim=1) - 0.2
            return torch.minimum(a, b), x.new_zeros((x.shape[0], 0))

    p = (-0.3 * n_front + 0.2 * n_front)[None]
    assert not bool(visibility(Two(), p, n_front[None], views)[0, 0])
    assert bool(
        visibility(
            AnalyticSphere(0.2, (-0.3 * n_front).tolist()).double(), p, n_front[None], views
        )[0, 0]
    )


def test_visibility_respects_image_and_mask():
    scene, views = _scene_views()
    field = AnalyticSphere(0.55).double()
    n = torch.nn.functional.normalize(views.centers[0], dim=0)
    views.masks[0] = False
    proj = project_to_views((0.55 * n)[None], views)
    assert not bool(proj.in_view[0, 0])
    assert not bool(visibility(field, (0.55 * n)[None], n[None], views, projection=proj)[0, 0])


def test_normal_maps_of_analytic_sphere():
    scene = sphere_scene(n_views=2, width=32, height=24, normalized_radius=0.55)
    views = ViewSet.from_modality(scene.thermal, dtype=D)
    nm = render_normal_maps(AnalyticSphere(0.55).double(), views, progress=False)
    for i, cam in enumerate(scene.thermal.cameras):
        hit = np.isfinite(nm[i, ..., 0])
        inner = scene.thermal.masks[i] & hit
        assert inner.sum() > 0.9 * scene.thermal.masks[i].sum()
        # AoLP of the rendered normals = the scene's analytic AoLP (mod π)
        n_cam = nm[i][inner] @ cam.R.T
        phi = np.arctan2(n_cam[:, 1], n_cam[:, 0]) % np.pi
        err = np.abs((phi - scene.thermal.aolp[i][inner] + np.pi / 2) % np.pi - np.pi / 2)
        assert err.max() < 1e-3


def test_bilinear_matches_scipy():
    from scipy.ndimage import map_coordinates

    _, views = _scene_views(n_views=2)
    g = torch.Generator().manual_seed(0)
    maps = torch.rand(2, views.height, views.width, 1, generator=g, dtype=D)
    uv = torch.rand(5, 2, 2, generator=g, dtype=D) * torch.tensor(
        [views.width - 1, views.height - 1]
    )
    out = views.bilinear(maps, uv)
    for i in range(2):
        ref = map_coordinates(
            maps[i, ..., 0].numpy(), [uv[:, i, 1].numpy(), uv[:, i, 0].numpy()], order=1
        )
        np.testing.assert_allclose(out[:, i, 0].numpy(), ref, atol=1e-12)


def test_sphere_footprint_matches_world_geometry():
    from tpmvs.geometry import pixel_grid
    from tpmvs.render.views import sphere_footprint

    scene = sphere_scene(n_views=2, width=40, height=30, normalized_radius=0.9)
    views = ViewSet.from_modality(scene.thermal, dtype=D)
    fp = sphere_footprint(views).numpy()
    cam = scene.thermal.cameras[1]
    o, d = pixel_rays(pixel_grid(40, 30), cam.K, cam.R, cam.t)
    oc = o - views.offset
    closest = np.linalg.norm(oc - (oc * d).sum(-1, keepdims=True) * d, axis=-1)
    ref = closest < views.scale  # the world sphere that scale_mat maps the unit sphere to
    assert 0 < ref.sum() < ref.size and np.array_equal(fp[1], ref)
    assert fp[1][scene.thermal.masks[1]].all()
