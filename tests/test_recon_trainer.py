"""End-to-end trainer: smoke run, outputs, resume, Ctrl-C checkpoint, NaN guard, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import trimesh

from tpmvs.errors import SceneError
from tpmvs.fields import FieldConfig
from tpmvs.recon import preset, reconstruct
from tpmvs.recon import trainer as T
from tpmvs.recon.synthetic import sphere_scene
from tpmvs.render import TraceConfig, VisibilityConfig

CENTER = np.array([0.01, -0.02, 0.03])


def tiny(**kw):
    """The small preset shrunk to seconds: a 32-wide field on a 48×36 sphere scene."""
    cfg = preset("small").replace(
        field=FieldConfig(width=32, n_freqs=2),
        epochs=2,
        steps_per_epoch=5,
        batch_pixels=192,
        eikonal_points=64,
        trace=TraceConfig(n_steps=16, n_samples=24, n_secant=4),
        vis=VisibilityConfig(n_steps=8),
        mesh_resolution=40,
        progress=False,
        log_every=1,
        cpu_threads=1,
        device="cpu",
    )
    return cfg.replace(**kw)


@pytest.fixture(scope="module")
def scene():
    return sphere_scene(n_views=6, width=48, height=36)


def test_smoke_run_writes_every_output(scene, tmp_path):
    res = reconstruct(scene, tmp_path, tiny())
    assert res.steps == 10 and res.rollbacks == 0
    for name in ("mesh.ply", "config.json", "history.json", "checkpoints/latest.pt"):
        assert (tmp_path / name).is_file(), name
    assert len(list((tmp_path / "normals").glob("*.npy"))) == 6
    assert (tmp_path / "normals" / "compare.png").is_file()
    cfg = json.loads((tmp_path / "config.json").read_text())
    assert cfg["field"]["width"] == 32 and cfg["total_steps"] == 10
    mesh = trimesh.load(tmp_path / "mesh.ply")
    r = np.linalg.norm(mesh.vertices - CENTER, axis=1)
    # world units: the 0.05 sphere, roughly (10 steps from a 0.6 init sphere ≈ 0.055)
    assert 0.035 < r.mean() < 0.07
    nm = np.load(tmp_path / "normals" / "000.npy")
    assert nm.shape == (36, 48, 3) and np.isnan(nm[0, 0]).all()
    assert all(np.isfinite(h["total"]) for h in res.history)


@pytest.mark.slow
def test_training_fits_the_sphere(scene, tmp_path):
    res = reconstruct(scene, tmp_path, tiny(epochs=8, steps_per_epoch=10, mesh_resolution=64))
    mesh = trimesh.load(res.mesh_path)
    r = np.linalg.norm(mesh.vertices - CENTER, axis=1)
    assert abs(r.mean() - 0.05) < 0.0025 and r.std() < 0.002
    first, last = res.history[0], res.history[-1]
    assert last["tsc"] < first["tsc"]


def test_ctrl_c_checkpoint_and_resume_give_the_same_state(scene, tmp_path, interrupt_training):
    """Killed at step 4 (Ctrl-C), resumed: ends where an uninterrupted run ends."""
    full = reconstruct(scene, tmp_path / "a", tiny(normal_maps=False))
    restore = interrupt_training(4)
    with pytest.raises(KeyboardInterrupt):
        reconstruct(scene, tmp_path / "b", tiny(normal_maps=False))
    state = torch.load(tmp_path / "b" / "checkpoints" / "latest.pt", weights_only=False)
    assert state["step"] == 4
    restore()
    resumed = reconstruct(scene, tmp_path / "b", tiny(normal_maps=False), resume=True)
    assert resumed.steps == full.steps == 10
    for (k, a), b in zip(full.field.state_dict().items(), resumed.field.state_dict().values()):
        torch.testing.assert_close(a, b, atol=1e-6, rtol=1e-5, msg=k)


def test_nan_guard_rolls_back(scene, tmp_path, monkeypatch):
    real = T.training_losses
    calls = {"n": 0}

    def sometimes_nan(*a, **k):
        total, logs, m = real(*a, **k)
        calls["n"] += 1
        return (total * float("nan") if calls["n"] in (4, 5) else total), logs, m

    monkeypatch.setattr(T, "training_losses", sometimes_nan)
    res = reconstruct(scene, tmp_path, tiny(normal_maps=False))
    assert res.rollbacks == 2 and res.steps == 10
    assert all(torch.isfinite(p).all() for p in res.field.parameters())


def test_errors_before_training(scene, tmp_path):
    bad = sphere_scene(n_views=3, width=32, height=24)
    bad.thermal.masks[1] = False
    with pytest.raises(SceneError, match="mask is empty"):
        reconstruct(bad, tmp_path, tiny())
    assert not (tmp_path / "checkpoints").exists()
    with pytest.raises(SceneError, match="no checkpoint"):
        reconstruct(scene, tmp_path / "fresh", tiny(), resume=True)


def test_cli_reconstruct_on_a_scene_folder(scene, tmp_path):
    from tpmvs.cli.main import main
    from tpmvs.data import write_scene

    write_scene(tmp_path / "scene", scene)
    over = tmp_path / "over.json"
    over.write_text(json.dumps({k: v for k, v in tiny().to_dict().items() if k != "progress"}))
    out = tmp_path / "run"
    args = [str(tmp_path / "scene"), str(out), "--config", str(over), "--no-progress"]
    assert main(["reconstruct", *args, "--epochs", "1"]) == 0
    assert (out / "mesh.ply").is_file()
    assert json.loads((out / "config.json").read_text())["epochs"] == 1
    assert main(["reconstruct", str(tmp_path / "nope"), str(out)]) == 1
    assert main(["reconstruct", *args, "--preset", "huge"]) == 1


def test_learning_rate_schedule(scene):
    run = T.Run(scene, tiny(lr=1e-3, lr_final_factor=0.1, lr_warmup_steps=4), torch.device("cpu"))
    assert run.total_steps == 10
    lrs = [run.lr_at(s) for s in range(10)]
    assert lrs[0] == pytest.approx(0.25e-3 * 0.1**0.0)
    assert lrs[3] == pytest.approx(1e-3 * 0.1**0.3)
    assert lrs[9] == pytest.approx(1e-3 * 0.1**0.9)
