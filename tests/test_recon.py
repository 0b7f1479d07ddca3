"""Losses (TSC, silhouette, Eikonal), schedules, config, methods, validation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tpmvs.errors import InputError, SceneError
from tpmvs.fields import AnalyticEllipsoid, AnalyticSphere
from tpmvs.recon import PRESETS, TrainConfig, preset
from tpmvs.recon.losses import (
    eikonal_loss,
    projected_tangents,
    silhouette_loss,
    step_schedule,
    tsc_loss,
)
from tpmvs.recon.methods import TSCMethod, make_method
from tpmvs.recon.sampling import PixelSampler
from tpmvs.recon.step import build_surface, make_batch, schedule
from tpmvs.recon.synthetic import sphere_scene
from tpmvs.recon.validate import validate_modality
from tpmvs.render import ViewSet

D = torch.float64


def test_tangent_convention_on_analytic_sphere():
    """SPEC §1: nᵀt(φ) = 0 for the true normal, t = sin φ r₁ − cos φ r₂ (world frame)."""
    scene = sphere_scene(n_views=3, width=40, height=30)
    mod = scene.thermal
    views = ViewSet.from_modality(mod, dtype=D)
    field = AnalyticSphere(0.55).double()
    from tpmvs.render import render_normal_maps

    nm = render_normal_maps(field, views, progress=False)
    for i in range(3):
        m = mod.masks[i] & np.isfinite(nm[i, ..., 0])
        phi = torch.as_tensor(mod.aolp[i][m], dtype=D)[:, None]
        t = projected_tangents(phi, views.R[i : i + 1])[:, 0]
        n = torch.as_tensor(nm[i][m], dtype=D)
        assert float((n * t).sum(1).abs().max()) < 1e-4
        # the paper's form r₁ cos φ' − r₂ sin φ' with φ' from the vertical: same line
        assert torch.allclose(t.norm(dim=1), torch.ones(len(t), dtype=D))


def test_tsc_loss_matches_naive_reference():
    g = torch.Generator().manual_seed(0)
    n = torch.nn.functional.normalize(torch.randn(6, 3, generator=g, dtype=D), dim=1)
    t = torch.nn.functional.normalize(torch.randn(6, 4, 3, generator=g, dtype=D), dim=2)
    vis = torch.rand(6, 4, generator=g) > 0.4
    vis[2] = False  # seen by nobody: left out
    w = torch.rand(6, 4, generator=g, dtype=D)
    ref, count = 0.0, 0
    for p in range(6):
        num = sum(float(w[p, i]) * float(n[p] @ t[p, i]) ** 2 for i in range(4) if vis[p, i])
        den = sum(float(w[p, i]) for i in range(4) if vis[p, i])
        if den > 0:
            ref, count = ref + num / den, count + 1
    assert float(tsc_loss(n, t, vis, w)) == pytest.approx(ref / count, rel=1e-12)
    assert float(tsc_loss(n, t, torch.zeros_like(vis))) == 0.0


def test_silhouette_loss_formula_and_sign():
    f = torch.tensor([-0.2, 0.3, 0.05, -0.01], dtype=D)
    m = torch.tensor([True, False, True, False])
    a = 50.0
    sig = torch.sigmoid(-a * f)
    bce = -(m * torch.log(sig) + (~m) * torch.log(1 - sig))
    ref = bce.sum() / (a * 10)
    assert float(silhouette_loss(f, m, a, 10)) == pytest.approx(float(ref), rel=1e-10)
    # inside the mask ↔ negative SDF: the right sign costs less than the wrong one
    right = silhouette_loss(torch.tensor([-0.1], dtype=D), torch.tensor([True]), a, 1)
    wrong = silhouette_loss(torch.tensor([0.1], dtype=D), torch.tensor([True]), a, 1)
    assert float(right) < 1e-3 < float(wrong)


def test_eikonal_loss():
    x = torch.rand(50, 3, dtype=D) - 0.5
    _, g = AnalyticSphere(0.3).double().sdf_and_gradient(x, create_graph=False)
    assert float(eikonal_loss(g)) < 1e-20
    assert float(eikonal_loss(2 * g)) == pytest.approx(1.0)


def test_schedules_follow_spec():
    cfg = preset("paper")
    assert [schedule(cfg, e).silhouette for e in (0, 9, 10, 25, 49)] == [50, 50, 25, 12.5, 3.125]
    assert [schedule(cfg, e).alpha for e in (0, 10, 20)] == [50, 100, 200]
    assert schedule(cfg, 49).eikonal == 0.1
    assert step_schedule(50, 2, 1, 30, 1600) == 1600


def test_paper_preset_is_spec_section_4():
    p = PRESETS["paper"]
    f = p.field
    assert (f.kind, f.width, f.depth, f.skip_in, f.n_freqs, f.softplus_beta) == (
        "mlp",
        512,
        8,
        (4,),
        10,
        100.0,
    )
    assert (p.lr, p.lambda_silhouette, p.lambda_eikonal, p.epochs, p.batch_pixels) == (
        1e-3,
        50.0,
        0.1,
        50,
        4096,
    )
    assert p.lr_final_factor == 1.0 and p.method == "tpmvs" and p.visibility == "trace"
    assert set(PRESETS) >= {"small", "fast", "paper"}


def test_config_roundtrip_and_errors():
    import json

    cfg = preset("small")
    back = TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert back == cfg
    with pytest.raises(InputError, match="lambda_silhoutte"):
        TrainConfig.from_dict({"lambda_silhoutte": 1})
    with pytest.raises(InputError, match=r"config\.field"):
        TrainConfig.from_dict({"field": {"widht": 3}})
    with pytest.raises(InputError, match="preset"):
        preset("huge")
    with pytest.raises(InputError, match="method"):
        make_method("nerf")
    assert preset("small") is not preset("small")


def _surface(field, scene, n=400):
    views = ViewSet.from_modality(scene.thermal, dtype=D)
    method = TSCMethod()
    cfg = preset("small")
    method.prepare(scene.thermal, views, cfg)
    sampler = PixelSampler(views.masks, "mask", 1.0, seed=0)
    batch = make_batch(views, sampler, n)
    surf = build_surface(field, method, views, batch, cfg)
    return method, batch, surf


def test_tsc_of_true_sphere_is_zero_and_of_ellipsoid_is_not():
    scene = sphere_scene(n_views=8, width=64, height=48, normalized_radius=0.55)
    method, batch, surf = _surface(AnalyticSphere(0.55).double(), scene)
    assert surf.sel.numel() > 300 and surf.vis.sum(1).min() >= 1
    assert float(surf.vis.float().mean()) < 0.9  # some views do not see a point
    tsc = float(method.loss(batch, surf)["tsc"].detach())
    assert tsc < 1e-5
    method, batch, surf = _surface(AnalyticEllipsoid((0.6, 0.5, 0.4)).double(), scene)
    assert float(method.loss(batch, surf)["tsc"].detach()) > 100 * max(tsc, 1e-7)


def test_tsc_gradient_moves_towards_truth():
    """One gradient step on the radius of a wrong-centred sphere lowers the TSC."""
    from torch import nn

    scene = sphere_scene(n_views=6, width=48, height=36, normalized_radius=0.55)
    field = AnalyticSphere(0.55).double()
    field.center = nn.Parameter(torch.tensor([0.05, 0.0, 0.0], dtype=D))
    method, batch, surf = _surface(field, scene)
    loss = method.loss(batch, surf)["tsc"]
    loss.backward()
    assert float(field.center.grad[0]) > 0  # descent moves the centre back to 0


def _bad(modality_change, scene=None):
    scene = scene or sphere_scene(n_views=4, width=32, height=24)
    modality_change(scene.thermal)
    return scene


def test_validation_empty_mask():
    scene = _bad(lambda m: m.masks.__setitem__(2, False))
    with pytest.raises(SceneError, match=r"masks/002\.png"):
        validate_modality(scene.thermal, "/data/s")


def test_validation_cameras_and_scale_mat():
    from dataclasses import replace

    def inside(m):
        m.cameras[1] = replace(m.cameras[1], t=m.cameras[1].R @ -m.scale_mat[:3, 3])

    with pytest.raises(SceneError, match="world_mat_1: camera lies inside"):
        validate_modality(_bad(inside).thermal, "/s")

    def away(m):  # turn the camera 180° about its y axis: same centre, looks away
        flip = np.diag([-1.0, 1.0, -1.0])
        m.cameras[3] = replace(m.cameras[3], R=flip @ m.cameras[3].R, t=flip @ m.cameras[3].t)

    with pytest.raises(SceneError, match="world_mat_3: the unit sphere of scale_mat is behind"):
        validate_modality(_bad(away).thermal, "/s")

    def aniso(m):
        m.scale_mat[1, 1] *= 2

    with pytest.raises(SceneError, match="isotropic"):
        validate_modality(_bad(aniso).thermal, "/s")

    def nan_aolp(m):
        m.aolp[0][m.masks[0]] = np.nan

    with pytest.raises(SceneError, match="non-finite AoLP"):
        validate_modality(_bad(nan_aolp).thermal, "/s")


def test_pixel_sampler_is_deterministic_and_respects_masks():
    masks = torch.zeros(3, 10, 12, dtype=torch.bool)
    masks[1, 2:5, 3:7] = True
    a = PixelSampler(masks, "mask", 1.0, seed=5)
    b = PixelSampler(masks, "mask", 1.0, seed=5)
    va, fa = a.sample(200)
    vb, fb = b.sample(200)
    assert torch.equal(va, vb) and torch.equal(fa, fb)
    assert bool(masks.reshape(3, -1)[va, fa].all())
    vu, _ = PixelSampler(masks, "uniform", 0.0, seed=1).sample(3000)
    assert set(vu.tolist()) == {0, 1, 2}
    with pytest.raises(InputError, match="pixel_sampling"):
        PixelSampler(masks, "stratified", 0.5, 0)


def test_batch_without_surface_points():
    """A field with no zero set inside the sphere: no TSC points, the silhouette pulls."""
    scene = sphere_scene(n_views=4, width=32, height=24)
    field = AnalyticSphere(0.3, learnable=True).double()
    field.radius.data.fill_(-0.2)  # f = ‖x‖ + 0.2 > 0 everywhere
    method, batch, surf = _surface(field, scene, n=100)
    assert surf.sel.numel() == 0 and surf.points.shape == (0, 3)
    loss = method.loss(batch, surf)["tsc"]
    assert float(loss.detach()) == 0.0
    sil = silhouette_loss(surf.f_star, batch.mask, 50.0, 100)
    sil.backward()
    assert float(field.radius.grad) < 0  # descent grows the radius towards the mask
