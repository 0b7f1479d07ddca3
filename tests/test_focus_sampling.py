"""Residual-driven pixel sampling (``TrainConfig.residual_fraction``,
``tpmvs.recon.focus``). Oracles: the sampler's frequencies against its weights (a
multinomial's expectation), and on a sphere seen by a turntable the closed form of the
TSC residual of an AoLP turned by a known angle: ``(nᵀtᵢ)² = sin²θᵢ sin²δ``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from tpmvs.errors import InputError
from tpmvs.fields.analytic import AnalyticSphere
from tpmvs.recon.config import TrainConfig, preset
from tpmvs.recon.focus import MISS_SCORE, depth_points, residual_map
from tpmvs.recon.losses import point_view_means, weighted_view_mean
from tpmvs.recon.methods import make_method
from tpmvs.recon.sampling import PixelSampler
from tpmvs.recon.synthetic import sphere_scene
from tpmvs.recon.trainer import Run, reconstruct
from tpmvs.render.depth_visibility import render_depth_maps
from tpmvs.render.views import ViewSet

RADIUS_N = 0.55  # sphere_scene's radius in normalised coordinates


@pytest.fixture(scope="module")
def scene():
    return sphere_scene(n_views=8, width=96, height=72)


def _method(modality, views):
    m = make_method("tpmvs")
    m.prepare(modality, views, TrainConfig(phase="emission"))
    return m


def test_focus_share_is_drawn_in_proportion_to_the_weights():
    masks = torch.zeros(2, 10, 10, dtype=torch.bool)
    masks[:, 2:8, 2:8] = True
    w = torch.zeros(2, 10, 10)
    w[0, 3, 3], w[0, 5, 6], w[1, 7, 2] = 1.0, 2.0, 7.0
    s = PixelSampler(masks, "uniform", 0.0, seed=0)
    s.set_focus(w, 1.0)
    v, f = s.sample(40000)
    g = (v * 100 + f).numpy()
    got = np.array([(g == 33).mean(), (g == 56).mean(), (g == 172).mean()])
    np.testing.assert_allclose(got, [0.1, 0.2, 0.7], atol=0.01)  # sd ≈ 0.0023
    assert np.isin(g, [33, 56, 172]).all()  # nothing drawn where the weight is 0


def test_focus_comes_out_of_the_in_mask_share_and_zero_weights_give_it_back():
    masks = torch.zeros(1, 20, 20, dtype=torch.bool)
    masks[0, 5:15, 5:15] = True
    w = torch.zeros(1, 20, 20)
    w[0, 0, 0] = 1.0  # a pixel outside the mask, to tell the shares apart
    s = PixelSampler(masks, "mask", 0.5, seed=1)
    s.set_focus(w, 0.2)
    v, f = s.sample(4000)
    inside = masks.reshape(-1)[f].float().mean()
    # 0.3 from the mask, 0.2 on pixel 0, half uniform (a quarter of the image is mask)
    assert inside == pytest.approx(0.3 + 0.5 * 0.25, abs=0.03)
    assert (f == 0).float().mean() == pytest.approx(0.2 + 0.5 / 400, abs=0.02)
    s.set_focus(torch.zeros(1, 20, 20), 0.2)  # nothing to focus on: the mask's share again
    assert s.focus is None
    f2 = s.sample(4000)[1]
    assert masks.reshape(-1)[f2].float().mean() == pytest.approx(0.5 + 0.5 * 0.25, abs=0.03)
    u = PixelSampler(masks, "uniform", 0.0, seed=1)
    u.set_focus(w, 0.2)  # uniform mode: out of the uniform share
    assert (u.sample(4000)[1] == 0).float().mean() == pytest.approx(0.2 + 0.8 / 400, abs=0.02)
    with pytest.raises(InputError, match="in-mask share"):
        s.set_focus(w, 0.6)  # more than the 0.5 in the mask
    with pytest.raises(InputError, match="residual_fraction"):
        s.set_focus(torch.full((1, 20, 20), float("nan")), 0.25)


def test_the_true_sphere_scores_near_zero_and_a_turned_aolp_its_closed_form(scene):
    mod = scene.thermal
    views = ViewSet.from_modality(mod, dtype=torch.float64)
    field = AnalyticSphere(RADIUS_N)
    maps = render_depth_maps(field, views, factor=2)
    true = residual_map(field, _method(mod, views), views, maps, 2).numpy()
    masks = mod.masks
    assert true.shape == masks.shape and (true[~masks] == 0).all()
    assert np.median(true[masks]) < 1e-4 and np.quantile(true[masks], 0.95) < 2e-3

    delta = np.radians(30.0)
    turned = dataclasses.replace(mod, aolp=(mod.aolp + delta) % np.pi)
    score = residual_map(field, _method(turned, views), views, maps, 2)
    # closed form at each depth pixel's point, over the views it faces and lies in the mask of
    vs, rows, cols, x = depth_points(views, maps)
    n = x / x.norm(dim=1, keepdim=True)
    axis = views.R[:, 2, :]  # optical axes (world); θᵢ from them, AoLP = camera-frame azimuth
    sin2 = 1 - (n @ axis.T) ** 2
    facing = ((views.centers[None] - x[:, None]) * n[:, None]).sum(-1) > 0
    uv, depth = views.project(x)
    flat, inside = views.pixel_index(uv)
    in_mask = views.lookup(views.masks.to(torch.float64), flat) > 0.5
    seen = (facing & inside & in_mask & (depth > 0)).to(torch.float64)
    want = np.sin(delta) ** 2 * (seen * sin2).sum(1) / seen.sum(1)
    got = score[vs, rows * 2, cols * 2]  # the depth pixel's top-left image pixel
    on = views.masks[vs, rows * 2, cols * 2]
    err = (got - want)[on].abs().numpy()
    assert np.median(err) < 2e-3 and np.quantile(err, 0.9) < 0.01  # limb views differ


def test_a_masked_region_the_surface_misses_scores_the_most(scene):
    mod = scene.thermal
    views = ViewSet.from_modality(mod, dtype=torch.float64)
    method = _method(mod, views)
    grown = views.masks.clone()
    grown[:, :6, :6] = True  # a corner no ray of the sphere reaches: a lost part
    views2 = dataclasses.replace(views, masks=grown)
    field = AnalyticSphere(RADIUS_N)
    maps = render_depth_maps(field, views2, factor=2)
    score = residual_map(field, method, views2, maps, 2)
    assert (score[:, :6, :6] == MISS_SCORE).all()
    assert float(score[views.masks].max()) < 0.2  # every sphere pixel below the miss


def _tiny(**kw):
    cfg = preset("small")
    cfg.epochs, cfg.steps_per_epoch, cfg.batch_pixels = 2, 5, 256
    cfg.mesh_resolution, cfg.normal_maps, cfg.visibility, cfg.depth_every = 32, False, "depth", 4
    cfg.confidence_map = False
    return dataclasses.replace(cfg, **kw)


def test_the_trainer_rescores_at_every_depth_refresh_and_checks_the_option(scene, tmp_path):
    run = Run(scene, _tiny(residual_fraction=0.3), torch.device("cpu"))
    assert run.focus and run.sampler.focus is None  # nothing scored before the first step
    seen = []
    for _ in range(6):
        run.train_step()
        seen.append(None if run.sampler.focus is None else run.sampler.focus_cdf[-1].item())
    assert seen[0] is not None and seen[0] == seen[3] and seen[4] != seen[3]  # steps 0 and 4
    res = reconstruct(scene, tmp_path / "r", _tiny(residual_fraction=0.3))
    assert res.steps == 10 and (tmp_path / "r" / "mesh.ply").exists()
    with pytest.raises(InputError, match=r"residual_fraction.*depth"):
        Run(scene, _tiny(residual_fraction=0.3, visibility="trace"), torch.device("cpu"))
    with pytest.raises(InputError, match="residual_fraction"):
        Run(scene, _tiny(residual_fraction=0.6), torch.device("cpu"))  # small: 0.5 in the mask
    with pytest.raises(InputError, match="residual_fraction"):
        Run(scene, _tiny(residual_fraction=-0.1), torch.device("cpu"))


def test_point_view_means_is_the_naive_weighted_mean_per_point():
    g = torch.Generator().manual_seed(0)
    e, w = torch.rand(50, 6, generator=g), torch.rand(50, 6, generator=g)
    vis = torch.rand(50, 6, generator=g) > 0.5
    vis[7] = False  # seen by no view
    means, keep = point_view_means(e, vis, w)
    for p in range(50):
        ww = [w[p, i].item() for i in range(6) if vis[p, i]]
        ee = [e[p, i].item() for i in range(6) if vis[p, i]]
        want = sum(a * b for a, b in zip(ww, ee, strict=True)) / sum(ww) if ww else 0.0
        assert means[p].item() == pytest.approx(want, rel=1e-6) and keep[p] == bool(ww)
    assert weighted_view_mean(e, vis, w).item() == pytest.approx(means[keep].mean().item())


def test_ctrl_c_and_resume_continue_the_depth_maps_and_the_focus(
    scene, tmp_path, interrupt_training
):
    """Killed at step 5, between refreshes (0, 4, 8): the resumed run draws from the
    maps and scores of step 4, as the uninterrupted run does, and ends where it ends."""
    cfg = _tiny(residual_fraction=0.3)
    full = reconstruct(scene, tmp_path / "a", cfg)
    restore = interrupt_training(5)
    with pytest.raises(KeyboardInterrupt):
        reconstruct(scene, tmp_path / "b", cfg)
    restore()
    resumed = reconstruct(scene, tmp_path / "b", cfg, resume=True)
    assert resumed.steps == full.steps == 10
    for (k, a), b in zip(full.field.state_dict().items(), resumed.field.state_dict().values()):
        torch.testing.assert_close(a, b, atol=1e-6, rtol=1e-5, msg=k)
