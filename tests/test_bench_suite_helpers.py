"""The suite benchmark's summary helpers (``benchmarks/bench_suite.py``,
``benchmarks/suite_compare.py``), on hand-made rows."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from bench_suite import (
    capture_tag,
    demosaiced_scene,
    masked_scene,
    scene_for,
    worst_band_recall,
)
from suite_compare import table


def test_worst_band_recall_leaves_out_unseen_bands():
    bands = [
        {"recall": 0.10, "unobserved_share": 0.9},  # mostly unseen: not counted
        {"recall": 0.20, "unobserved_share": 0.3},  # a base a third unseen: not counted
        {"recall": 0.74, "unobserved_share": 0.05},
        {"recall": 0.25, "unobserved_share": 0.0},
        {"recall": float("nan"), "unobserved_share": 0.0},  # an empty band
    ]
    assert worst_band_recall({"by_height": bands}) == 0.25
    assert math.isnan(worst_band_recall({}))  # no regions: no figure


def _write(folder: Path, name: str, obs: float, deg: float) -> None:
    row = {"chamfer_pct": obs, "chamfer_obs_pct": obs, "normal_deg": deg, "coverage": 0.99}
    (folder / name).mkdir(parents=True)
    (folder / name / "row.json").write_text(json.dumps(row))


def test_compare_ends_with_the_geometric_mean_of_the_ratios(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for name, (oa, ob) in {"x": (0.1, 0.2), "y": (0.4, 0.2), "z": (0.3, 0.3)}.items():
        _write(a, name, oa, 2.0)
        _write(b, name, ob, 4.0)
    _write(a, "only_a", 0.5, 1.0)  # not in b: not in the mean
    last = table([("a", a), ("b", b)], ["x", "y", "z", "only_a"]).strip().splitlines()[-1]
    # ratios 2, 0.5, 1 (geometric mean 1) and normals 2, 2, 2
    assert last.startswith("| geometric mean of the ratios")
    assert "1.000, 2.000 (3 objects)" in last


def test_capture_tag_names_a_sensor_size_only_when_it_is_not_the_default():
    # the cached scenes of earlier sessions keep their folders' names
    assert capture_tag(24, [20.0]) == "v24_e20"
    assert capture_tag(24, [20.0, -10.0], (320, 256)) == "v24_e20_-10"
    assert capture_tag(48, [20.0], (640, 512)) == "v48_e20_640x512"
    assert capture_tag(24, [20.0], subpixels=3, average=16) == "v24_e20_ss3_avg16"
    assert capture_tag(24, [20.0], (320, 256), 1, 1) == "v24_e20"


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))


def test_masked_scene_thresholds_the_images_and_keeps_the_truth(tmp_path):
    """``--masks``: the copy's masks are ``thermal_mask`` of each view's Stokes image
    (``s0``: of its s0), the ground truth is the scene's, and a changed rule makes
    the copy again."""
    import numpy as np

    from tpmvs.data.io import load_scene
    from tpmvs.polarimetry import thermal_mask
    from tpmvs.simulate import Sensor, SimConfig, load_object, simulate_scene

    scene = tmp_path / "s"
    cfg = SimConfig(n_views=2, sensor=Sensor(width=48, height=40, pitch_um=80.0), subpixels=3)
    simulate_scene(load_object("vase", size_m=0.15), scene, cfg, progress=False)
    assert masked_scene(scene, "gt") == scene
    got = masked_scene(scene, "level=0.5")
    a, b = load_scene(scene).thermal, load_scene(got).thermal
    for i in range(2):
        np.testing.assert_array_equal(b.masks[i], thermal_mask(a.stokes[i], level=0.5))
        np.testing.assert_array_equal(b.stokes[i], a.stokes[i])
    cut = load_scene(masked_scene(scene, "s0")).thermal.masks
    np.testing.assert_array_equal(cut, [thermal_mask(a.stokes[i][..., 0]) for i in range(2)])
    assert (got / "gt" / "mesh.ply").read_bytes() == (scene / "gt" / "mesh.ply").read_bytes()
    otsu = masked_scene(scene, "otsu")
    assert not np.array_equal(load_scene(otsu).thermal.masks, b.masks)
    stamp = got / "mask_rule.json"
    stamp.write_text(stamp.read_text().replace("0.5", "0.25"))  # made by another rule
    masked_scene(scene, "level=0.5")
    assert '"level": 0.5' in stamp.read_text()


def test_mosaic_scene_is_the_raw_frame_and_centred_is_made_from_it(tmp_path):
    """``--mosaic``: the cached scene holds the raw frame's samples (superpixel, not
    the simulator's default), and ``demosaiced_scene(.., "centred")`` gives the images
    the simulator itself writes with centred demosaicing from the same noisy frame.
    (The simulator's default became centred on 2026-12-22; a cache made since then
    was demosaiced twice until the suite asked for superpixel.)"""
    import numpy as np

    from tpmvs.data.io import load_scene
    from tpmvs.simulate import Sensor, SimConfig, load_object, simulate_scene

    raw = scene_for("vase", "vase", tmp_path, 2, [20.0], size=(24, 20), mosaic=True)
    meta = json.loads((raw / "scene.json").read_text())
    assert meta["modalities"]["thermal"]["mosaic"]["demosaic"] == "superpixel"
    got = load_scene(demosaiced_scene(raw, "centred")).thermal
    direct = tmp_path / "direct"
    sensor = Sensor(width=48, height=40)
    cfg = SimConfig(n_views=2, sensor=sensor, thermal_mosaic=True, mosaic_demosaic="centred")
    mesh = load_object("vase", up="y", max_edge_px=2.0 * 320 / 24)
    simulate_scene(mesh, direct, cfg, progress=False, object_name="vase")
    want = load_scene(direct).thermal
    assert np.asarray(got.images).shape == (2, 20, 24, 4)
    np.testing.assert_allclose(got.images, want.images, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(got.masks, want.masks)
    with pytest.raises(SystemExit, match="superpixel scene"):
        demosaiced_scene(direct, "centred")
