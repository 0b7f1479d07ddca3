"""A coarse-to-fine grid field loaded from a checkpoint meshes like the field that was
saved: the level mask is not in the state dict, so loading must set it from the step
(issue 12: ``bench_suite --from-run`` and ``reconstruct --resume`` of a finished run)."""

from __future__ import annotations

import numpy as np
import torch
import trimesh

from tpmvs.recon.checkpoint import load_checkpoint
from tpmvs.recon.config import preset
from tpmvs.recon.synthetic import sphere_scene
from tpmvs.recon.trainer import Run, reconstruct


def _tiny_fast():
    cfg = preset("fast").replace(
        epochs=1, steps_per_epoch=6, batch_pixels=256, eikonal_points=128, mesh_resolution=32,
        normal_maps=False, progress=False, depth_every=4, reliability_noise=1e-3, device="cpu",
        cpu_threads=1,
    )  # fmt: skip
    cfg.field.grid_options = {**cfg.field.grid_options, "max_res": 32, "c2f_every": 2}
    return cfg


def test_loaded_grid_field_has_the_levels_of_its_step_and_meshes_the_same(tmp_path):
    scene = sphere_scene(n_views=4, width=40, height=32, normalized_radius=0.5)
    cfg = _tiny_fast()
    torch.manual_seed(0)
    res = reconstruct(scene, tmp_path, cfg)
    trained = trimesh.load(res.mesh_path)
    levels = res.field.active_levels
    assert levels > res.field.cfg.c2f_start  # the run enabled finer levels than at step 0

    run = Run(scene, cfg, torch.device("cpu"))
    assert run.field.active_levels == res.field.cfg.c2f_start  # a fresh field: step 0
    run.load(load_checkpoint(tmp_path / "checkpoints" / "latest.pt", torch.device("cpu")))
    assert run.field.active_levels == levels
    x = torch.rand(500, 3) - 0.5
    torch.testing.assert_close(run.field.sdf(x), res.field.sdf(x))

    again = reconstruct(scene, tmp_path, cfg, resume=True)  # finished: only meshes again
    assert again.steps == res.steps
    remeshed = trimesh.load(again.mesh_path)
    assert remeshed.vertices.shape == trained.vertices.shape
    np.testing.assert_allclose(remeshed.vertices, trained.vertices, atol=1e-7)
