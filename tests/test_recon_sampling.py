"""MVAS-style pixel domain (mask grown by a band), epochs as passes, detached surface points."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import ndimage

from tpmvs.errors import InputError
from tpmvs.fields import FieldConfig
from tpmvs.recon import preset
from tpmvs.recon import trainer as T
from tpmvs.recon.methods import make_method
from tpmvs.recon.sampling import PixelSampler
from tpmvs.recon.step import build_surface, make_batch
from tpmvs.recon.synthetic import sphere_scene
from tpmvs.render import TraceConfig, VisibilityConfig
from tpmvs.render.views import ViewSet, mask_band


@pytest.fixture(scope="module")
def scene():
    return sphere_scene(n_views=4, width=48, height=36)


@pytest.fixture(scope="module")
def views(scene):
    return ViewSet.from_modality(scene.thermal, torch.device("cpu"))


@pytest.mark.parametrize("band", [0, 1, 5, 31])
def test_mask_band_is_the_city_block_dilation(views, band):
    got = mask_band(views, band).numpy()
    cross = ndimage.generate_binary_structure(2, 1)
    for v, m in enumerate(views.masks.numpy()):
        ref = ndimage.binary_dilation(m, cross, iterations=band) if band else m
        assert np.array_equal(got[v], ref)


def test_mask_band_rejects_a_negative_width(views):
    with pytest.raises(InputError, match="band_px"):
        mask_band(views, -1)


def test_an_epoch_is_one_pass_over_the_domain(views):
    dom = mask_band(views, 3)
    s = PixelSampler(views.masks, "uniform", 0.5, 0, dom)
    n = int(dom.sum())
    assert s.steps_per_pass(64) == -(-n // 64)
    assert s.steps_per_pass(n) == 1 and s.steps_per_pass(n + 1) == 1
    whole = PixelSampler(views.masks, "uniform", 0.5, 0, None)
    assert whole.steps_per_pass(100) == -(-views.n_views * views.height * views.width // 100)
    vid, flat = s.sample(5000)
    assert bool(dom.reshape(views.n_views, -1)[vid, flat].all())  # never outside the band


def _tiny(**kw):
    return preset("paper").replace(
        field=FieldConfig(width=32, n_freqs=2),
        epochs=2,
        batch_pixels=256,
        eikonal_points=64,
        trace=TraceConfig(n_steps=16, n_samples=24, n_secant=4),
        vis=VisibilityConfig(n_steps=8),
        progress=False,
        device="cpu",
        **kw,
    )


def test_planned_steps_matches_the_run(scene):
    for kw in ({}, {"band_px": 2}, {"sample_domain": "sphere"}, {"steps_per_epoch": 7}):
        cfg = _tiny(**kw)
        run = T.Run(scene, cfg, torch.device("cpu"))
        assert T.planned_steps(scene, cfg) == run.total_steps
        assert run.total_steps == cfg.epochs * run.steps_per_epoch
    with pytest.raises(InputError, match="sample_domain"):
        T.planned_steps(scene, _tiny(sample_domain="ring"))


def test_detached_points_are_the_same_points_without_the_implicit_term(scene):
    surfaces = {}
    for mode in ("implicit", "detached"):
        cfg = _tiny(surface_points=mode)
        run = T.Run(scene, cfg, torch.device("cpu"))
        batch = make_batch(run.views, PixelSampler(run.views.masks, "mask", 1.0, 3), 256)
        surfaces[mode] = build_surface(run.field, make_method("tpmvs"), run.views, batch, cfg, None)
    a, b = surfaces["implicit"], surfaces["detached"]
    assert a.points.shape[0] > 50
    torch.testing.assert_close(a.points, b.points)  # same values (IDR's formula is exact at θ₀)
    torch.testing.assert_close(a.normals, b.normals)
    assert a.points.requires_grad and not b.points.requires_grad
    assert b.normals.requires_grad  # the normals still carry ∂n/∂θ
    with pytest.raises(InputError, match="surface_points"):
        build_surface(
            run.field, make_method("tpmvs"), run.views, batch, _tiny(surface_points="x"), None
        )


def test_surface_watch_warns_once_after_patience_iterations_without_hits():
    w = T.SurfaceWatch(patience=3)
    assert [w.update(h, i) for i, h in enumerate([0.0, 0.0, 0.5, 0.0, 0.0])] == [None] * 5
    msg = w.update(0.0, 5)  # the third miss in a row
    assert msg is not None and "iteration 5" in msg and "lr=1e-4" in msg
    assert w.update(0.0, 6) is None  # once only


def test_tile_places_every_panel_row_major():
    from tpmvs.recon.outputs import tile

    panels = [np.full((4, 12, 3), k / 10) for k in range(7)]
    out = tile(panels, gutter=2)
    cols = round(np.sqrt(7 * 4 / 12))  # 2 columns, 4 rows
    assert out.shape == (4 * 4 + 3 * 2, cols * 12 + (cols - 1) * 2, 3)
    for k in range(7):
        r, c = divmod(k, cols)
        np.testing.assert_array_equal(out[r * 6 : r * 6 + 4, c * 14 : c * 14 + 12], k / 10)
    assert (out[18:22, 14:26] == 0).all()  # the empty eighth cell is black
    assert (out[4:6] == 0.5).all()  # gutters are grey
