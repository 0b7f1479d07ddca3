"""The grid TV prior in the training loss (``TrainConfig.lambda_tv``).

Oracles: a NumPy re-implementation of the TV term, ``torch.autograd.gradcheck``,
and a finite-difference roughness measure of the grid tables and of the SDF.
"""

from __future__ import annotations

import numpy as np
import torch

from tpmvs.fields.grid import GridFieldConfig, GridSDF
from tpmvs.recon.config import preset
from tpmvs.recon.step import training_losses
from tpmvs.recon.synthetic import sphere_scene
from tpmvs.recon.trainer import Run

GRID = {"n_levels": 3, "base_res": 8, "max_res": 16, "hidden": 16, "c2f_every": 0}


def _noisy_grid(seed: int = 0) -> GridSDF:
    torch.manual_seed(seed)
    field = GridSDF(GridFieldConfig(**GRID))
    with torch.no_grad():
        field.table.normal_(0.0, 0.1)
        field.mlp[-1].weight.normal_(0.0, 0.3)  # so that the features reach the SDF
    return field


def _levels(field: GridSDF) -> list[np.ndarray]:
    table = field.table.detach().double().numpy()
    out, start = [], 0
    for res in field.resolutions:
        out.append(table[start : start + res**3].reshape(res, res, res, -1))
        start += res**3
    return out


def _naive_tv(field: GridSDF) -> float:
    """Sum over levels and axes of res * mean squared neighbour difference."""
    total = 0.0
    for g in _levels(field):
        res = g.shape[0]
        for axis in range(3):
            total += res * float(np.mean(np.diff(g, axis=axis) ** 2))
    return total


def _table_roughness(field: GridSDF) -> float:
    """Mean squared discrete Laplacian of every level's features (second differences)."""
    vals = []
    for g in _levels(field):
        lap = sum(np.diff(g, n=2, axis=a)[tuple(slice(1, -1) if b != a else slice(None)
                                                for b in range(3))]
                  for a in range(3))  # fmt: skip
        vals.append(float(np.mean(lap**2)))
    return float(np.mean(vals))


def _sdf_roughness(field: GridSDF, n: int = 20, h: float = 0.04) -> float:
    """Mean squared 7-point finite-difference Laplacian of the SDF in [-0.6, 0.6]³."""
    t = torch.linspace(-0.6, 0.6, n, dtype=torch.float64)
    x = torch.stack(torch.meshgrid(t, t, t, indexing="ij"), -1).reshape(-1, 3).float()
    with torch.no_grad():
        f0 = field.sdf(x).double()
        lap = -6 * f0
        for a in range(3):
            e = torch.zeros(3)
            e[a] = h
            lap = lap + field.sdf(x + e).double() + field.sdf(x - e).double()
    return float((lap / h**2).pow(2).mean())


def test_tv_loss_matches_a_numpy_reference():
    field = _noisy_grid()
    assert abs(float(field.tv_loss().detach()) - _naive_tv(field)) < 1e-5 * _naive_tv(field)


def test_tv_loss_is_differentiable():
    field = _noisy_grid().double()
    start = int(field.offsets[1])
    base = field.table.detach().clone()
    del field.table  # a plain tensor attribute instead of the parameter

    def tv_of(block: torch.Tensor) -> torch.Tensor:  # the first 64 vertices of level 0
        field.table = torch.cat([block, base[64:]])
        return field.tv_loss()

    assert start >= 64
    block = base[:64].clone().requires_grad_(True)
    assert torch.autograd.gradcheck(tv_of, (block,), eps=1e-6, atol=1e-6)


def _run(lambda_tv: float) -> Run:
    scene = sphere_scene(n_views=4, width=32, height=24, normalized_radius=0.5)
    cfg = preset("fast").replace(
        epochs=1, steps_per_epoch=2, batch_pixels=256, eikonal_points=128, progress=False,
        visibility="trace", reliability_noise=1e-3, device="cpu", lambda_tv=lambda_tv,
    )  # fmt: skip
    cfg.field.grid_options = {**cfg.field.grid_options, **GRID}
    torch.manual_seed(0)
    run = Run(scene, cfg, torch.device("cpu"))
    with torch.no_grad():
        run.field.table.normal_(0.0, 0.05, generator=torch.Generator().manual_seed(1))
    return run


def _losses(run: Run):
    state = run.sampler.state()
    out = training_losses(run.field, run.method, run.views, run.sampler, run.cfg, 0)
    run.sampler.set_state(state)
    return out


def test_training_loss_adds_lambda_tv_times_tv():
    run = _run(0.0)
    total0, logs0, _ = _losses(run)
    assert "tv" not in logs0  # off: the term is not computed at all
    lam = 0.5
    run.cfg.lambda_tv = lam
    total1, logs1, _ = _losses(run)
    tv = _naive_tv(run.field)  # all levels are active (c2f_every=0)
    assert tv > 0
    assert abs(logs1["tv"] - tv) < 1e-5 * tv
    assert abs(float((total1 - total0).detach()) - lam * tv) < 1e-4 * lam * tv + 1e-6
    # the gradient of the difference is lam * grad(TV) on the table
    g0 = torch.autograd.grad(total0, run.field.table)[0]
    g1 = torch.autograd.grad(total1, run.field.table)[0]
    run.field.table.grad = None
    g_tv = torch.autograd.grad(run.field.tv_loss(), run.field.table)[0]
    torch.testing.assert_close(g1 - g0, lam * g_tv, atol=1e-7, rtol=1e-4)
    assert float(g_tv.abs().sum()) > 0


def test_tv_alone_smooths_a_noisy_grid():
    field = _noisy_grid()
    before_t, before_f = _table_roughness(field), _sdf_roughness(field)
    opt = torch.optim.Adam([field.table], lr=1e-2)
    for _ in range(15):
        opt.zero_grad()
        field.tv_loss().backward()
        opt.step()
    after_t, after_f = _table_roughness(field), _sdf_roughness(field)
    assert after_t < 0.5 * before_t
    assert after_f < 0.5 * before_f
