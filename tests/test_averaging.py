"""``average_from``: the mesh comes from the mean of the field's parameters over the last
steps (issue 12). Oracles: the mean and the moving average of recorded states computed
naively, and an uninterrupted run against one that stopped and resumed."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from tpmvs.errors import InputError
from tpmvs.recon.averaging import ParameterAverage
from tpmvs.recon.config import preset
from tpmvs.recon.synthetic import sphere_scene
from tpmvs.recon.trainer import reconstruct


def _states(n: int, seed: int = 0) -> list[dict[str, torch.Tensor]]:
    g = torch.Generator().manual_seed(seed)
    return [
        {"w": torch.randn(3, 4, generator=g), "steps": torch.tensor(k)} for k in range(1, n + 1)
    ]


class _Holder(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.w = nn.Parameter(torch.zeros(3, 4))
        self.register_buffer("steps", torch.tensor(0))


def _feed(avg: ParameterAverage, states) -> _Holder:
    m = _Holder()
    for k, st in enumerate(states, start=1):
        m.load_state_dict(st)
        avg.update(m, k)
    return m


def test_the_plain_mean_is_the_mean_of_the_states_from_start_on():
    states = _states(9)
    avg = ParameterAverage(start=4)
    m = _feed(avg, states)
    assert avg.n == 6
    want = np.mean([s["w"].numpy() for s in states[3:]], axis=0)
    assert avg.copy_to(m)
    np.testing.assert_allclose(m.w.detach().numpy(), want, rtol=1e-6, atol=1e-6)
    assert int(m.steps) == 9  # an integer buffer is the last step's, not averaged


def test_the_moving_average_follows_its_recurrence():
    states, d = _states(7, seed=1), 0.8
    avg = ParameterAverage(start=2, decay=d)
    m = _feed(avg, states)
    want = states[1]["w"].numpy().astype(np.float64)
    for s in states[2:]:
        want = d * want + (1 - d) * s["w"].numpy()
    avg.copy_to(m)
    np.testing.assert_allclose(m.w.detach().numpy(), want, rtol=1e-5, atol=1e-6)


def test_an_empty_average_leaves_the_module_alone():
    avg = ParameterAverage(start=5)
    m = _feed(avg, _states(3))
    before = m.w.detach().clone()
    assert not avg.copy_to(m)
    torch.testing.assert_close(m.w.detach(), before)


def test_a_saved_average_with_other_settings_is_not_continued():
    avg = ParameterAverage(start=2)
    _feed(avg, _states(4))
    other = ParameterAverage(start=3)
    other.load(avg.state())
    assert other.n == 0
    same = ParameterAverage(start=2)
    same.load(avg.state())
    assert same.n == avg.n == 3


def _tiny(**kw):
    cfg = preset("fast").replace(
        epochs=2, steps_per_epoch=4, batch_pixels=256, eikonal_points=128, mesh_resolution=32,
        normal_maps=False, progress=False, depth_every=4, reliability_noise=1e-3, device="cpu",
        cpu_threads=1, log_every=1, lambda_carve=0.0, lambda_points=0.0,
        silhouette_components=False, mesh_hull_px=None, **kw,
    )  # fmt: skip
    cfg.field.grid_options = {**cfg.field.grid_options, "max_res": 32, "c2f_every": 2}
    return cfg


def test_the_trainer_meshes_the_mean_of_its_last_steps(tmp_path):
    scene = sphere_scene(n_views=4, width=40, height=32, normalized_radius=0.5)
    seen = []

    def record(step, _t, field):  # log_every=1: the field after every step
        seen.append((step, {k: v.detach().clone() for k, v in field.state_dict().items()}))

    torch.manual_seed(0)
    res = reconstruct(scene, tmp_path / "avg", _tiny(average_from=0.5), callback=record)
    assert [s for s, _ in seen] == list(range(1, 9))
    tail = [st for s, st in seen if s >= 4]  # ceil(0.5 * 8) = 4: steps 4..8
    for name, v in res.field.state_dict().items():
        if v.is_floating_point():
            want = torch.stack([st[name] for st in tail]).mean(0)
            torch.testing.assert_close(v, want, rtol=1e-5, atol=1e-6)
    last = seen[-1][1]
    moved = [not torch.equal(res.field.state_dict()[k], last[k]) for k in last]
    assert any(moved)  # the mesh's field is not the last step's

    # the same training without averaging ends at the last step's state
    torch.manual_seed(0)
    plain = reconstruct(scene, tmp_path / "plain", _tiny())
    for name, v in plain.field.state_dict().items():
        torch.testing.assert_close(v, last[name])


def test_a_resumed_run_continues_its_average(tmp_path, interrupt_training):
    """Stopped by Ctrl-C at step 5 (3 steps averaged), resumed: the same mean as one run."""
    scene = sphere_scene(n_views=4, width=40, height=32, normalized_radius=0.5)
    cfg = _tiny(average_from=0.25, visibility="trace")
    torch.manual_seed(0)
    whole = reconstruct(scene, tmp_path / "whole", cfg)
    restore = interrupt_training(5)
    torch.manual_seed(0)
    with pytest.raises(KeyboardInterrupt):
        reconstruct(scene, tmp_path / "split", cfg)
    saved = torch.load(tmp_path / "split" / "checkpoints" / "latest.pt", weights_only=True)
    assert saved["step"] == 5 and saved["average"]["n"] == 4  # steps 2..5
    restore()
    again = reconstruct(scene, tmp_path / "split", cfg, resume=True)
    assert again.steps == whole.steps == 8
    for name, v in whole.field.state_dict().items():
        torch.testing.assert_close(again.field.state_dict()[name], v, atol=1e-6, rtol=1e-5)

    # a finished run meshed again without averaging gets the last step's field back
    last = reconstruct(scene, tmp_path / "split", cfg.replace(average_from=None), resume=True)
    ckpt = torch.load(tmp_path / "split" / "checkpoints" / "latest.pt", weights_only=True)
    for name, v in ckpt["modules"]["field"].items():
        torch.testing.assert_close(last.field.state_dict()[name], v)


@pytest.mark.parametrize(
    ("key", "value"), [("average_from", 1.0), ("average_from", -0.1), ("average_decay", 1.0)]
)
def test_bad_average_options_are_named(tmp_path, key, value):
    scene = sphere_scene(n_views=4, width=40, height=32, normalized_radius=0.5)
    opts = {"average_from": 0.5, key: value}
    with pytest.raises(InputError, match=key):
        reconstruct(scene, tmp_path, _tiny(**opts))


def test_a_finished_run_without_an_average_is_meshed_as_it_was_with_a_warning(tmp_path, capsys):
    scene = sphere_scene(n_views=4, width=40, height=32, normalized_radius=0.5)
    torch.manual_seed(0)
    plain = reconstruct(scene, tmp_path, _tiny())
    last = {k: v.clone() for k, v in plain.field.state_dict().items()}
    capsys.readouterr()
    again = reconstruct(scene, tmp_path, _tiny(average_from=0.5), resume=True)
    assert "no step was averaged" in capsys.readouterr().err
    for name, v in again.field.state_dict().items():
        torch.testing.assert_close(v, last[name])
