"""``tpmvs ingest`` end to end: synthetic captures (ground truth from the generator,
a sphere traced in closed form through the written cameras), the real IMX250MZR
frame as the visible modality of a one-view capture, and bad input.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy import ndimage

from tpmvs.capture import synthetic as S
from tpmvs.capture.ingest import ingest_capture
from tpmvs.capture.layout import load_capture
from tpmvs.capture.rig import load_calibration
from tpmvs.cli.main import main
from tpmvs.data.io import load_scene, validate_scene
from tpmvs.errors import SceneError
from tpmvs.geometry import pixel_grid, pixel_rays
from tpmvs.polarimetry.mask import DEFAULT_LEVEL

SHARED = Path(os.environ.get("TPMVS_SHARED", Path(__file__).resolve().parents[2] / "shared"))
REAL = SHARED / "data" / "polarization" / "camera_IMX250MZR.png"


def _cache(request, tmp_path_factory):
    cache = getattr(request.config, "cache", None)
    return cache.mkdir("tpmvs-capture") if cache else tmp_path_factory.mktemp("capture")


@pytest.fixture(scope="module")
def synth(request, tmp_path_factory):
    return S.cached_synthetic_capture(
        _cache(request, tmp_path_factory), n_views=6, n_calib=8, n_frames=2
    )


@pytest.fixture(scope="module")
def ingested(synth, tmp_path_factory):
    work = tmp_path_factory.mktemp("ingest")
    cap = shutil.copytree(synth[0], work / "capture")
    code = main(["ingest", str(cap), str(work / "scene")])
    assert code == 0
    return cap, work / "scene", synth[1]


def _sphere_truth(cam, center, radius):
    """Mask, AoLP (= normal azimuth) and cos(zenith) of the sphere through ``cam``."""
    o, d = pixel_rays(pixel_grid(cam.width, cam.height), cam.K, cam.R, cam.t)
    oc = o - center
    b = (d * oc).sum(-1)
    disc = b**2 - ((oc**2).sum(-1) - radius**2)
    hit = disc > 0
    x = o + (-b - np.sqrt(np.maximum(disc, 0)))[..., None] * d
    n_cam = ((x - center) / radius) @ cam.R.T
    return hit, np.arctan2(n_cam[..., 1], n_cam[..., 0]) % np.pi, -(n_cam * (d @ cam.R.T)).sum(-1)


def test_scene_is_valid_and_matches_truth(ingested):
    _, scene_dir, truth = ingested
    assert not [p for p in validate_scene(scene_dir) if p.severity == "error"]
    scene = load_scene(scene_dir)
    th = scene.thermal
    assert (th.n_views, th.width, th.height) == (6, 320, 256)
    er = float(truth["extinction_ratio"])
    for i, cam in enumerate(th.cameras):
        R_true, t_true = truth["R_thermal"][i], truth["t_thermal"][i]
        dR = np.rad2deg(np.arccos(np.clip((np.trace(cam.R @ R_true.T) - 1) / 2, -1, 1)))
        assert dR < 0.2
        assert np.linalg.norm(cam.center - (-R_true.T @ t_true)) < 1.5e-3
        hit, phi, cos_t = _sphere_truth(cam, truth["sphere_center"], float(truth["sphere_radius"]))
        # the capture's mask_level 0.5: its sphere's s0 is uniform out to the edge
        iou = (hit & th.masks[i]).sum() / (hit | th.masks[i]).sum()
        assert iou > 0.99  # poses, stereo and undistortion together (0.98 without undistortion)
        shift = np.subtract(ndimage.center_of_mass(th.masks[i]), ndimage.center_of_mass(hit))
        assert np.abs(shift).max() < 0.25  # px; skipping undistortion shifts it by ~0.5
        inner = ndimage.binary_erosion(hit & th.masks[i], iterations=2)
        s = th.stokes[i][inner]
        # the polarizer's total transmission (1 + 1/er) stays in the counts
        np.testing.assert_allclose(np.median(s[:, 0]), 3000 * (1 + 1 / er), rtol=0.01)
        # flat field divided out: 0.2 % here, 1.5 % with the gain pattern left in
        assert s[:, 0].std() / s[:, 0].mean() < 0.006
        bg = ~ndimage.binary_dilation(hit | th.masks[i], iterations=3)
        bg[:20], bg[-20:], bg[:, :20], bg[:, -20:] = False, False, False, False
        s0_bg = th.stokes[i][..., 0][bg]  # ambient 400 counts; fixed-pattern offsets gone
        assert abs(s0_bg.mean() - 400 * (1 + 1 / er)) < 2 and s0_bg.std() < 25
        dolp = np.hypot(s[:, 1], s[:, 2]) / s[:, 0]
        dolp_true = 0.2 * (1 - cos_t[inner] ** 2)
        assert np.median(np.abs(dolp - dolp_true)) < 0.005
        strong = dolp_true > 0.05
        # uncorrected, the extinction ratio would scale DoLP by (er - 1)/(er + 1) = 0.935
        np.testing.assert_allclose(np.median(dolp[strong] / dolp_true[strong]), 1.0, atol=0.02)
        aolp = 0.5 * np.arctan2(s[strong, 2], s[strong, 1]) % np.pi
        err = np.abs((aolp - phi[inner][strong] + np.pi / 2) % np.pi - np.pi / 2)
        assert np.rad2deg(np.median(err)) < 1.0
    c = np.linalg.solve(th.scale_mat, [*truth["sphere_center"], 1.0])[:3]
    assert np.linalg.norm(c) + truth["sphere_radius"] / th.scale_mat[0, 0] < 1.0


def test_extras_summary_and_contact_sheet(ingested):
    cap, scene_dir, _ = ingested
    rep = json.loads((scene_dir / "capture" / "ingest.json").read_text())
    assert len(rep["turntable"]["angles_deg"]) == 6 and rep["turntable"]["rms_px"] < 0.5
    sheet = cv2.imread(str(scene_dir / "capture" / "aolp_contact_sheet.png"))
    assert sheet is not None and sheet.shape[0] >= 256 and sheet.max() > 0
    cal = json.loads((cap / "calibration.json").read_text())
    assert set(cal) >= {"thermal", "visible", "stereo"} and "rms_px" in cal["stereo"]


def test_scene_and_extras_appear_together(ingested, monkeypatch):
    """A failure while writing SCENE/capture/ (after the scene itself) keeps the old
    scene whole and leaves no staging folder behind."""
    import tpmvs.capture.ingest as ingest_module

    cap, scene_dir, _ = ingested
    before = {p.relative_to(scene_dir): p.stat().st_mtime_ns for p in scene_dir.rglob("*")}
    siblings = set(scene_dir.parent.iterdir())

    def broken_sheet(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(ingest_module, "contact_sheet", broken_sheet)
    with pytest.raises(OSError, match="disk full"):
        ingest_capture(cap, scene_dir, force=True)
    after = {p.relative_to(scene_dir): p.stat().st_mtime_ns for p in scene_dir.rglob("*")}
    assert after == before
    assert set(scene_dir.parent.iterdir()) == siblings


def test_existing_scene_is_refused_then_kept_on_failure(ingested, tmp_path, capsys):
    cap, scene_dir, _ = ingested
    before = (scene_dir / "scene.json").read_bytes()
    assert main(["ingest", str(cap), str(scene_dir)]) == 1
    assert "--force" in capsys.readouterr().err
    broken = shutil.copytree(cap, tmp_path / "broken")
    for p in (broken / "views" / "002" / "thermal").glob("090_*"):
        p.unlink()
    with pytest.raises(SceneError, match=r"views/002/thermal.*angle 90"):
        ingest_capture(broken, scene_dir, force=True)
    assert (scene_dir / "scene.json").read_bytes() == before
    assert len(list((scene_dir / "thermal" / "images").iterdir())) == 24


def test_mixed_frame_sizes_name_the_file(ingested, tmp_path):
    cap = shutil.copytree(ingested[0], tmp_path / "cap")
    bad = cap / "views" / "001" / "thermal" / "045_1.tiff"
    import tifffile

    tifffile.imwrite(bad, np.zeros((240, 320), np.uint16))
    with pytest.raises(SceneError, match=r"045_1\.tiff"):
        ingest_capture(cap, tmp_path / "scene")
    assert not (tmp_path / "scene").exists()


def test_markers_of_another_dictionary_name_the_files(ingested, tmp_path):
    cap = shutil.copytree(ingested[0], tmp_path / "cap")
    meta = json.loads((cap / "capture.json").read_text())
    meta["markers"]["dictionary"] = "DICT_APRILTAG_36h11"
    (cap / "capture.json").write_text(json.dumps(meta))
    with pytest.raises(SceneError, match=r"DICT_APRILTAG_36h11.*000/markers\.png"):
        ingest_capture(cap, tmp_path / "scene")


def test_mask_level_of_capture_json(ingested, tmp_path):
    """The capture's ``thermal.mask_level`` reaches the threshold masks: at the default
    0.3 the masks of this uniform sphere grow by a ring of edge pixels, no more."""
    cap = shutil.copytree(ingested[0], tmp_path / "cap")
    meta = json.loads((cap / "capture.json").read_text())
    for bad in (1.5, 0, "high", True):
        meta["thermal"]["mask_level"] = bad
        (cap / "capture.json").write_text(json.dumps(meta))
        with pytest.raises(SceneError, match=r"capture\.json.*thermal\.mask_level"):
            load_capture(cap)
    del meta["thermal"]["mask_level"]
    (cap / "capture.json").write_text(json.dumps(meta))
    assert load_capture(cap).thermal.mask_level == DEFAULT_LEVEL
    ingest_capture(cap, tmp_path / "scene")
    low = load_scene(tmp_path / "scene").thermal.masks
    half = load_scene(ingested[1]).thermal.masks
    assert (low >= half).all() and low.sum() > half.sum()
    ring = np.stack([ndimage.binary_dilation(h) & ~h for h in half])
    assert not (low & ~half & ~ring).any()


def test_an_empty_mask_names_the_view_or_the_file(ingested, tmp_path):
    """A view whose s0 shows nothing (a lens cap: noise only) and a user mask with no
    object pixel each stop the ingest with a message that says where."""
    from tpmvs.capture.preprocess import view_mask

    cap = shutil.copytree(ingested[0], tmp_path / "cap")
    capture = load_capture(cap)
    same = lambda img, nearest=False: img  # noqa: E731 (no distortion)
    noise = np.random.default_rng(0).normal(0.0, 3.0, (256, 320, 3))
    noise[..., 0] += 400.0  # a lens cap: the room's level, unpolarized, and noise
    with pytest.raises(SceneError, match=r"views/000.*empty: no warmer object.*mask_thermal\.png"):
        view_mask(capture, 0, "thermal", noise, same)
    cv2.imwrite(str(cap / "views" / "000" / "mask_thermal.png"), np.zeros((256, 320), np.uint8))
    with pytest.raises(SceneError, match=r"mask_thermal\.png.*empty"):
        view_mask(capture, 0, "thermal", noise, same)


def test_calibrate_cli_writes_calibration(ingested, tmp_path, capsys):
    out = tmp_path / "cal.json"
    assert main(["calibrate", str(ingested[0]), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "RMS" in printed and "stereo" in printed
    cal = json.loads(out.read_text())
    assert np.asarray(cal["thermal"]["K"]).shape == (3, 3) and len(cal["thermal"]["dist"]) == 5
    out.write_text("{}")  # a previous file is kept, not lost
    assert main(["calibrate", str(ingested[0]), "--out", str(out)]) == 0
    assert (tmp_path / "cal.json.bak").read_text() == "{}"
    assert json.loads(out.read_text())["thermal"] == cal["thermal"]


def _one_view_capture(root: Path, synth_root: Path, raw: np.ndarray) -> None:
    """Thermal frames of the synthetic view 0, the real mosaic frame as visible."""
    (root / "views" / "000").mkdir(parents=True)
    shutil.copytree(synth_root / "views" / "000" / "thermal", root / "views/000/thermal")
    shutil.copytree(synth_root / "shutter", root / "shutter")
    (root / "views/000/visible").mkdir()
    cv2.imwrite(str(root / "views/000/visible/000.png"), raw)
    h, w = raw.shape[0] // 2, raw.shape[1] // 2
    Kv = [[1400.0, 0, (w - 1) / 2], [0, 1400.0, (h - 1) / 2], [0, 0, 1]]
    cal = json.loads((synth_root / "truth.json").read_text())
    cam = {"K": cal["K_thermal"], "dist": cal["dist_thermal"], "width": 320, "height": 256}
    rig = {
        "format": "tpmvs-calibration/1",
        "thermal": cam,
        "visible": {"K": Kv, "dist": [0.0] * 5, "width": w, "height": h},
        "stereo": {"R_s": cal["R_s"], "t_s": cal["t_s"]},
    }
    (root / "calibration.json").write_text(json.dumps(rig))
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = cal["R_visible"][0], cal["t_visible"][0]
    meta = {
        "format": "tpmvs-capture/1",
        "views": 1,
        "thermal": {"kind": "angles", "extinction_ratio": 30.0},
        "visible": {"kind": "mosaic", "layout": "IMX250MZR", "bits": 8},
        "poses": [pose.tolist()],
        "bounding_sphere": {"center": cal["sphere_center"], "radius": 0.06},
    }
    (root / "capture.json").write_text(json.dumps(meta))


@pytest.mark.skipif(not REAL.is_file(), reason=f"real IMX250MZR frame not found at {REAL}")
def test_real_imx250mzr_frame_through_ingest(synth, tmp_path):
    raw = cv2.imread(str(REAL), cv2.IMREAD_GRAYSCALE)
    _one_view_capture(tmp_path / "cap", synth[0], raw)
    assert main(["ingest", str(tmp_path / "cap"), str(tmp_path / "scene")]) == 0
    vis = load_scene(tmp_path / "scene").visible
    h, w = raw.shape[0] // 2, raw.shape[1] // 2
    assert (vis.n_views, vis.width, vis.height) == (1, w, h) and vis.masks[0].any()
    # naive oracle: the 2x2 super-pixel [[90, 45], [135, 0]], zero distortion
    r = raw.astype(np.float64) / 255
    i90, i45, i135, i0 = r[0::2, 0::2], r[0::2, 1::2], r[1::2, 0::2], r[1::2, 1::2]
    np.testing.assert_allclose(vis.images[0], np.stack([i0, i45, i90, i135], -1), atol=1e-4)
    s1 = vis.stokes[0][..., 1]
    ok = np.isfinite(s1)
    np.testing.assert_allclose(s1[ok], (i0 - i90)[ok], atol=2e-4)


def test_polarization_camera_markers_and_visible_modality(request, tmp_path_factory, tmp_path):
    """A mosaic visible camera: calibrated, posed and written at demosaiced size."""
    cap, truth = S.cached_synthetic_capture(
        _cache(request, tmp_path_factory), n_views=3, n_calib=4, n_frames=1, visible_kind="mosaic"
    )
    assert cv2.imread(str(cap / "views/000/visible/000.png"), 0).shape == (960, 1280)
    cap = shutil.copytree(cap, tmp_path / "cap")
    ingest_capture(cap, tmp_path / "scene")
    scene = load_scene(tmp_path / "scene")
    vis, th = scene.visible, scene.thermal
    assert (vis.n_views, vis.width, vis.height) == (3, 640, 480) and vis.masks.any(
        axis=(1, 2)
    ).all()
    np.testing.assert_allclose(vis.cameras[0].K, truth["K_visible"], rtol=0.01, atol=3.0)
    cal = json.loads((cap / "calibration.json").read_text())["stereo"]
    for i in range(3):
        R, center = truth["R_visible"][i], -truth["R_visible"][i].T @ truth["t_visible"][i]
        dR = np.rad2deg(np.arccos(np.clip((np.trace(vis.cameras[i].R @ R.T) - 1) / 2, -1, 1)))
        assert dR < 0.2 and np.linalg.norm(vis.cameras[i].center - center) < 1.5e-3
        # thermal = stereo extrinsics composed with the visible pose, in the written scene
        np.testing.assert_allclose(
            th.cameras[i].R, np.asarray(cal["R_s"]) @ vis.cameras[i].R, atol=1e-9
        )


@pytest.mark.skipif(not REAL.is_file(), reason=f"real IMX250MZR frame not found at {REAL}")
def test_visible_bit_depth_mismatch_names_the_frame(synth, tmp_path):
    raw = cv2.imread(str(REAL), cv2.IMREAD_GRAYSCALE).astype(np.uint16) * 256  # 16-bit PNG
    _one_view_capture(tmp_path / "cap", synth[0], raw)
    with pytest.raises(SceneError, match=r"000\.png.*visible\.bits"):
        ingest_capture(tmp_path / "cap", tmp_path / "scene")


def test_thermal_masks_are_thermal_mask_of_the_stokes_images(ingested, monkeypatch, tmp_path):
    """The thermal camera (rotating polarizer) gives ``thermal_mask`` its Stokes image,
    so the edge is decided by coverage; told the camera is a mosaic, the same capture's
    masks are the cut in s0 alone."""
    import tpmvs.polarimetry as pol
    from tpmvs.capture import preprocess
    from tpmvs.polarimetry.mask import thermal_mask

    seen = []

    def spy(img, *a, **k):
        seen.append(np.shape(img))
        return thermal_mask(img, *a, **k)

    monkeypatch.setattr(pol, "thermal_mask", spy)
    cap = shutil.copytree(ingested[0], tmp_path / "cap")
    capture = load_capture(cap)
    same = lambda img, nearest=False: img  # noqa: E731 (no distortion)
    stokes = load_scene(ingested[1]).thermal.stokes[0]
    m, fit = preprocess.view_mask(capture, 0, "thermal", stokes, same)
    want, want_fit = thermal_mask(stokes, level=0.5, return_fit=True)
    np.testing.assert_array_equal(m, want)
    assert fit == want_fit
    mosaic = dataclasses.replace(capture.thermal, kind="mosaic")
    monkeypatch.setattr(capture, "thermal", mosaic)
    m, fit = preprocess.view_mask(capture, 0, "thermal", stokes, same)
    np.testing.assert_array_equal(m, thermal_mask(stokes[..., 0], level=0.5))
    assert seen == [stokes.shape, stokes.shape[:2]] and fit.reason == "mosaic camera"
    # the report says how every view's edge went
    edges = json.loads((ingested[1] / "capture" / "ingest.json").read_text())["mask_edges"]
    th = edges["thermal"]
    assert th["views"] == 6 and th["by_coverage"] + sum(th["not_why"].values()) == 6
    # this capture's sphere is drawn with a uniform s0 to its edge, which no emission
    # fits: each view says so, and keeps the cut
    from tpmvs.cli.ingest import format_mask_edges

    assert th["not_why"] == {"fit not trusted": 6}
    assert format_mask_edges(th).endswith(
        "in 0 of 6 view(s); the others: fit not trusted (6): the cut in s0"
    )
    line = format_mask_edges({"views": 2, "by_coverage": 2, "not_why": {},
                              "eta_median": 1.5, "eta_range": [1.48, 1.52]})  # fmt: skip
    assert line.endswith("in 2 of 2 view(s), fitted eta 1.50 (1.48-1.52)")


def test_a_kirchhoff_sphere_is_masked_by_its_coverage(request, tmp_path_factory, tmp_path):
    """A capture whose sphere emits as Kirchhoff says (η 1.5: darker towards the limb,
    its DoLP the emission's), through the ingest's flat field, extinction correction,
    the optics' blur and undistortion: every view's edge is decided by coverage, η
    comes out, and the masks match the sphere's coverage ≥ ½ (the renderer's, carried
    through the same undistortion) better than the cut in s0 of the same images."""
    from tpmvs.capture.preprocess import Undistorter
    from tpmvs.polarimetry import thermal_mask

    cap, truth = S.cached_synthetic_capture(
        _cache(request, tmp_path_factory), n_views=3, n_calib=6, n_frames=2, eta=1.5
    )
    cap = shutil.copytree(cap, tmp_path / "cap")
    assert "mask_level" not in json.loads((cap / "capture.json").read_text())["thermal"]
    report = ingest_capture(cap, tmp_path / "scene")
    e = report.mask_edges["thermal"]
    assert e["by_coverage"] == 3 and abs(e["eta_median"] - 1.5) <= 0.04, e
    cal = load_calibration(cap / "calibration.json").thermal
    und = Undistorter(cal.K, cal.dist, cal.width, cal.height)
    th = load_scene(tmp_path / "scene").thermal
    wrong, off = np.zeros(2, int), []
    for i in range(3):
        cover = und(truth["cover_thermal"][i].astype(np.float32))
        cut, got = thermal_mask(np.asarray(th.stokes[i])[..., 0]), np.asarray(th.masks[i])
        wrong += [(cut != (cover >= 0.5)).sum(), (got != (cover >= 0.5)).sum()]
        off.append(np.abs(cover[got != (cover >= 0.5)] - 0.5))
    # the cut drops limb pixels (11–17 per view here); what the edge rule gets wrong is
    # covered within a few hundredths of the threshold
    assert wrong[0] >= 20 and wrong[1] <= 0.8 * wrong[0], wrong
    assert np.concatenate(off).max() <= 0.2
