"""The visual-hull start of grid fields (``field.grid_options.init="hull"``, issue 12)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tpmvs.errors import InputError
from tpmvs.fields.grid import GridFieldConfig, GridSDF
from tpmvs.recon.config import preset
from tpmvs.recon.hull import hull_sdf, hull_sdf_grid, mask_signed_distance
from tpmvs.recon.synthetic import sphere_scene
from tpmvs.recon.trainer import Run
from tpmvs.render.views import ViewSet


def test_mask_signed_distance_is_the_distance_to_the_pixel_edges_of_a_rectangle():
    mask = np.zeros((30, 40), bool)
    mask[10:20, 5:25] = True  # edges at rows 9.5 and 19.5, columns 4.5 and 24.5
    d = mask_signed_distance(mask)
    col = 15  # far from the side edges: the distance is vertical
    for row in range(30):
        inside = 10 <= row < 20
        expect = -min(row - 9.5, 19.5 - row) if inside else min(abs(row - 9.5), abs(row - 19.5))
        assert d[row, col] == pytest.approx(expect, abs=1e-6)
    assert d[15, 0] == pytest.approx(4.5)  # left of the mask: horizontal
    line = np.zeros((9, 9), bool)
    line[4, :] = True
    assert mask_signed_distance(line)[4, 4] == pytest.approx(-0.5)


def _sphere_views():
    scene = sphere_scene(n_views=12, width=96, height=80, normalized_radius=0.5, fill=0.6)
    return scene, ViewSet.from_modality(scene.thermal, dtype=torch.float64)


def test_hull_of_a_sphere_contains_it_and_matches_the_cone_at_its_centre():
    _, views = _sphere_views()
    R = 0.5  # normalised radius
    centre = torch.zeros(1, 3, dtype=torch.float64)
    D = float(views.centers[0].norm())  # every camera is at the same distance
    f = float(views.K[0, 0, 0])
    # the silhouette cone of a sphere: half-angle asin(R / D); at depth D its
    # radius across the ray is D tan(asin(R / D)); the pixel grid moves it by <= 1.5 px
    # (the nearest background pixel centre, and the image centre between pixels)
    expect = -R * D / np.sqrt(D * D - R * R)
    got = float(hull_sdf(centre, views, margin_px=0.0))
    assert got == pytest.approx(expect, abs=1.5 * D / f)
    # the hull contains the object: on the sphere the hull SDF is <= 0 (within a pixel)
    rng = np.random.default_rng(0)
    dirs = rng.normal(size=(500, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    on = torch.as_tensor(R * dirs)
    px = (1.0 + 1e-6) * D / f
    assert float(hull_sdf(on, views, margin_px=0.0).max()) <= px
    assert float(hull_sdf(0.6 * on, views, margin_px=0.0).max()) < 0
    # outside it along the ring's plane, the hull is outside too
    ring = torch.tensor([[0.7, 0.0, 0.0], [0.0, 0.7, 0.0], [-0.7, 0.0, 0.0]], dtype=torch.float64)
    assert float(hull_sdf(ring, views, margin_px=0.0).min()) > 0
    # a margin grows every silhouette: the values drop by margin * depth / f
    grown = hull_sdf(0.6 * on, views, margin_px=2.0)
    assert bool((grown < hull_sdf(0.6 * on, views, margin_px=0.0)).all())


def test_hull_grid_is_the_pointwise_hull_and_the_unit_sphere_outside():
    _, views = _sphere_views()
    res = 17
    grid = hull_sdf_grid(views, res=res, margin_px=0.5)
    axis = torch.linspace(-1, 1, res, dtype=torch.float64)
    z, y, x = torch.meshgrid(axis, axis, axis, indexing="ij")
    pts = torch.stack([x, y, z], -1).reshape(-1, 3)
    naive = hull_sdf(pts, views, margin_px=0.5)  # every vertex, x fastest
    near = pts.norm(dim=-1) - 1 < 2 / (res - 1)
    assert torch.allclose(grid[near], naive[near])
    assert torch.equal(grid[~near], pts[~near].norm(dim=-1) - 1)  # a lower bound there
    assert bool((grid[~near] <= naive[~near] + 1e-12).all())


def test_hull_field_starts_as_its_base_with_exact_gradients_and_survives_a_state_dict():
    torch.manual_seed(0)
    cfg = GridFieldConfig(max_res=32, init="hull", init_res=20)
    field = GridSDF(cfg)
    assert field.needs_base
    with pytest.raises(InputError, match="8000 values"):
        field.set_base(torch.zeros(10))
    base = torch.randn(20**3) * 0.1
    field.set_base(base)
    assert not field.needs_base
    with torch.no_grad():  # a trained-looking residual, so both parts of the gradient count
        field.mlp[-1].weight.normal_(0, 0.1)
        field.table.normal_(0, 0.1)
    x = torch.rand(300, 3) * 2.4 - 1.2  # also outside the grid's cube
    s, g = field.sdf_and_gradient(x, create_graph=False)
    field.cfg.gradient = "autograd"
    s2, g2 = field.sdf_and_gradient(x, create_graph=False)
    assert torch.allclose(s, s2, atol=1e-6)
    assert torch.allclose(g, g2, atol=1e-4)
    other = GridSDF(GridFieldConfig(max_res=32, init="hull", init_res=20))
    other.load_state_dict(field.state_dict())
    other.cfg.gradient = "autograd"
    assert torch.equal(other.sdf(x), field.sdf(x))
    # at a grid vertex an untrained field is its base value
    fresh = GridSDF(GridFieldConfig(max_res=32, init="hull", init_res=20))
    fresh.set_base(base)
    vertex = torch.tensor([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])
    assert torch.allclose(fresh.sdf(vertex), base[[0, -1]], atol=1e-6)


def test_sphere_start_is_unchanged_and_a_bad_init_is_refused():
    with pytest.raises(InputError, match="'sphere' or 'hull'"):
        GridSDF(GridFieldConfig(init="ball"))
    field = GridSDF(GridFieldConfig(max_res=32, init_radius=0.4))
    assert "base_grid" not in field.state_dict()
    x = torch.rand(50, 3) - 0.5
    assert torch.allclose(field.sdf(x), x.norm(dim=-1) - 0.4, atol=1e-6)


def test_trainer_fills_the_hull_from_the_masks():
    scene = sphere_scene(n_views=6, width=48, height=40, normalized_radius=0.5)
    cfg = preset("fast").replace(
        device="cpu", cpu_threads=1, progress=False, reliability_noise=1e-3
    )
    cfg.field.grid_options = {**cfg.field.grid_options, "init": "hull", "init_res": 24}
    run = Run(scene, cfg, torch.device("cpu"))
    assert not run.field.needs_base
    # the untrained field is the hull: inside at the centre, outside at the corner
    pts = torch.tensor([[0.0, 0.0, 0.0], [0.9, 0.0, 0.0]])
    with torch.no_grad():
        s = run.field.sdf(pts)
    assert float(s[0]) < -0.4 and float(s[1]) > 0.2
