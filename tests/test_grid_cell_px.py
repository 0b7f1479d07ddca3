"""``TrainConfig.grid_cell_px``: a grid field's finest level refined until its cell is
at most so many pixels wide at the object. Oracles: the pixel footprint of a pinhole
camera in closed form (distance / focal length), and the doubling count it implies."""

from __future__ import annotations

import json
import math

import pytest
import torch

from tpmvs.errors import InputError
from tpmvs.fields import FieldConfig
from tpmvs.recon.config import preset
from tpmvs.recon.synthetic import sphere_scene
from tpmvs.recon.trainer import GRID_HASH_LOG2, fit_grid_to_pixels, pixel_footprint, reconstruct
from tpmvs.render.views import ViewSet


def _views(width: int, height: int) -> ViewSet:
    scene = sphere_scene(n_views=4, width=width, height=height)
    return ViewSet.from_modality(scene.thermal, dtype=torch.float64)


def _grid(**opts) -> FieldConfig:
    return FieldConfig(kind="grid", grid_options={"n_levels": 3, "base_res": 8, **opts})


def test_the_footprint_is_distance_over_focal_length():
    scene = sphere_scene(n_views=4, width=64, height=48, radius=0.05, distance=0.3)
    views = ViewSet.from_modality(scene.thermal, dtype=torch.float64)
    # sphere_scene: f = fill * H / 2 / tan(asin(r / d)); the normalised scale r / 0.55
    f = 0.6 * 48 / 2 / math.tan(math.asin(0.05 / 0.3))
    assert pixel_footprint(views) == pytest.approx(0.3 / (0.05 / 0.55) / f, rel=1e-9)


@pytest.mark.parametrize("cell_px", [0.3, 0.7, 1.5, 4.0])
def test_max_res_doubles_until_the_cell_fits(cell_px):
    views = _views(64, 48)
    px = pixel_footprint(views)
    fcfg = _grid(max_res=16)
    got = fit_grid_to_pixels(fcfg, views, cell_px)
    want = 16
    while 2 / (want - 1) > cell_px * px:  # the smallest doubling whose cell fits
        want *= 2
    assert got["max_res"] == want and got["pixel"] == pytest.approx(px)
    assert got["cell_px"] == pytest.approx(2 / (want - 1) / px) and got["cell_px"] <= cell_px
    assert fcfg.grid_options["max_res"] == want
    # dense while a level fits in 2^21 rows (128^3); past that, hashed into 2^21
    assert fcfg.grid_options.get("hash_log2") == (GRID_HASH_LOG2 if want**3 > 2**21 else None)


def test_a_fine_capture_gets_a_hashed_level_and_a_coarse_one_nothing():
    coarse, fine = _views(64, 48), _views(640, 480)  # ten times the pixels across
    a = _grid(max_res=128)
    assert fit_grid_to_pixels(a, coarse, 2.0)["max_res"] == 128
    assert a.grid_options["max_res"] == 128 and "hash_log2" not in a.grid_options
    b = _grid(max_res=128)
    got = fit_grid_to_pixels(b, fine, 2.0)
    assert got["max_res"] > 128 and b.grid_options["hash_log2"] == GRID_HASH_LOG2
    c = _grid(max_res=128, hash_log2=19)  # the user's own hash size stays
    assert fit_grid_to_pixels(c, fine, 2.0)["hash_log2"] == 19
    assert c.grid_options["hash_log2"] == 19


def test_no_rule_or_no_grid_changes_nothing():
    views = _views(640, 480)
    fcfg = _grid(max_res=16)
    assert fit_grid_to_pixels(fcfg, views, None) is None
    assert fcfg.grid_options["max_res"] == 16
    mlp = FieldConfig(kind="mlp")
    assert fit_grid_to_pixels(mlp, views, 1.0) is None and mlp.grid_options is None


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), float("inf"), True, "fine"])
def test_a_bad_cell_size_is_named(bad, tmp_path):
    scene = sphere_scene(n_views=4, width=32, height=24)
    cfg = preset("small").replace(epochs=1, steps_per_epoch=1, grid_cell_px=bad)
    cfg.field = _grid(max_res=16)
    with pytest.raises(InputError, match="grid_cell_px"):
        reconstruct(scene, tmp_path, cfg)


def test_the_trainer_builds_the_refined_grid_and_records_it(tmp_path):
    scene = sphere_scene(n_views=4, width=64, height=48)
    views = ViewSet.from_modality(scene.thermal, dtype=torch.float64)
    cfg = preset("small").replace(
        epochs=1, steps_per_epoch=2, normal_maps=False, progress=False, mesh_resolution=32
    )
    cfg.field = _grid(max_res=16)
    cfg = cfg.replace(grid_cell_px=0.5)
    res = reconstruct(scene, tmp_path / "run", cfg)
    want = 16
    while 2 / (want - 1) > 0.5 * pixel_footprint(views):
        want *= 2
    assert want > 16 and res.field.resolutions[-1] == want
    saved = json.loads((tmp_path / "run" / "config.json").read_text())["resolved_grid"]
    assert saved["max_res"] == want
    assert cfg.field.grid_options["max_res"] == 16  # the caller's config is not changed
