"""Smoke test of the ``fast`` preset: the whole pipeline for a few dozen steps on the
in-memory analytic sphere, with the sphere itself as the oracle."""

from __future__ import annotations

import torch

from tpmvs.fields.grid import GridSDF
from tpmvs.recon.config import preset
from tpmvs.recon.synthetic import sphere_scene
from tpmvs.recon.trainer import Run, reconstruct


def _small_fast(**changes):
    opts = dict(epochs=2, steps_per_epoch=10, batch_pixels=384, eikonal_points=256,
                mesh_resolution=40, normal_maps=False, progress=False, depth_every=8,
                reliability_noise=1e-3, device="cpu")  # fmt: skip
    cfg = preset("fast").replace(**{**opts, **changes})
    cfg.field.grid_options = {**cfg.field.grid_options, "max_res": 32, "c2f_every": 5}
    return cfg


def test_fast_preset_uses_its_parts():
    cfg = preset("fast")
    assert cfg.field.kind == "grid" and cfg.visibility == "depth"
    assert cfg.tsc_weighting in ("reliability", "none")
    # the twelfth session's two: the mesh clipped to the grown hull, spread neighbours
    assert cfg.mesh_hull_px == 1.0 and cfg.carve_min_sep_deg == 10.0


def test_fast_preset_moves_the_sphere_onto_the_truth(tmp_path):
    scene = sphere_scene(n_views=6, width=48, height=40, normalized_radius=0.5)
    cfg = _small_fast()
    torch.manual_seed(0)
    run = Run(scene, cfg, torch.device("cpu"))
    assert isinstance(run.field, GridSDF) and run.depth_vis is not None
    # the truth: a sphere of normalised radius 0.5 about the origin
    dirs = torch.nn.functional.normalize(torch.randn(2000, 3), dim=1)
    before = run.field.sdf(0.5 * dirs).abs().mean().item()
    losses = []
    while run.step < run.total_steps:
        logs = run.train_step()
        assert logs is not None, "non-finite loss in the fast preset"
        losses.append(logs["total"])
    with torch.no_grad():
        after = run.field.sdf(0.5 * dirs).abs().mean().item()
    assert run.field.active_levels == run.field.cfg.n_levels  # coarse-to-fine ran through
    assert run.depth_vis.n_refreshes >= 3  # refreshed every depth_every steps
    assert before > 0.09  # starts at radius 0.6
    assert after < 0.3 * before
    assert sum(losses[-5:]) < sum(losses[:5])


def test_fast_preset_reconstruct_writes_a_mesh(tmp_path):
    scene = sphere_scene(n_views=4, width=32, height=24, normalized_radius=0.5)
    res = reconstruct(scene, tmp_path / "run", _small_fast(epochs=1, steps_per_epoch=3))
    assert res.mesh_path.exists() and (tmp_path / "run" / "config.json").exists()


def test_a_hashed_fine_grid_trains_and_resumes(tmp_path):
    # every level but the coarsest in 2^12-row hashed tables: the field still moves
    # onto the sphere, and a checkpoint of it loads into the same run
    scene = sphere_scene(n_views=6, width=48, height=40, normalized_radius=0.5)
    cfg = _small_fast()
    cfg.field.grid_options = {**cfg.field.grid_options, "max_res": 64, "hash_log2": 12}
    res = reconstruct(scene, tmp_path / "run", cfg)
    assert res.field.hashed == [False, True, True, True, True]
    dirs = torch.nn.functional.normalize(
        torch.randn(2000, 3, generator=torch.Generator().manual_seed(0)), dim=1
    )
    with torch.no_grad():
        err = res.field.sdf(0.5 * dirs).abs().mean().item()
    assert err < 0.3 * 0.1  # started 0.1 off (radius 0.6)
    again = reconstruct(scene, tmp_path / "run", cfg, resume=True)
    assert again.steps == res.steps
    with torch.no_grad():
        torch.testing.assert_close(again.field.sdf(0.5 * dirs), res.field.sdf(0.5 * dirs))
