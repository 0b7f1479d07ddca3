"""The single-shot thermal mosaic camera: demosaicing oracles, the simulator's
per-sub-pixel render against the rotating polarizer, the IFOV error at edges, and
the ``mosaic`` entries of scene.json and capture.json."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest
import tifffile
import trimesh
from scipy import ndimage

from tpmvs.errors import InputError, SceneError
from tpmvs.geometry import look_at
from tpmvs.polarimetry import polarizer_images_from_stokes, stokes_from_polarizer_images
from tpmvs.polarimetry.mosaic import demosaic, layout_angles_deg, parse_layout, sample_mosaic
from tpmvs.simulate import Sensor, SimConfig, load_object, thermal_cameras
from tpmvs.simulate.mosaic import output_camera, raw_mosaic_frame, render_mosaic_view
from tpmvs.simulate.raycast import MeshCaster
from tpmvs.simulate.thermal import render_thermal_view

LAYOUTS = [((90, 45), (135, 0)), ((0, 45), (135, 90)), ((10, 55), (100, 145))]
SMALL = Sensor(width=96, height=80, pitch_um=40.0)  # raw array; same field of view as 320x256


def _config(**kw) -> SimConfig:
    """The mosaic camera; superpixel demosaicing (the sensor's samples as they are)
    unless ``kw`` says otherwise."""
    base = dict(n_views=1, netd_K=0.0, sensor=SMALL, thermal_mosaic=True)
    base["mosaic_demosaic"] = "superpixel"
    return SimConfig(**(base | kw))


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("method", ["superpixel", "centred", "bilinear"])
def test_uniform_polarized_scene_demosaics_to_the_exact_stokes(layout, method):
    stokes = np.array([3.0, 0.4, -0.7])
    angles = np.deg2rad(layout_angles_deg(layout))
    images = np.broadcast_to(polarizer_images_from_stokes(stokes, angles), (8, 10, 4))
    d = demosaic(sample_mosaic(images, layout), layout, method)
    got = stokes_from_polarizer_images(d.images, d.angles_rad)
    assert d.images.shape == ((8, 10, 4) if method == "bilinear" else (4, 5, 4))
    np.testing.assert_allclose(d.angles_rad, angles)
    np.testing.assert_allclose(got, np.broadcast_to(stokes, got.shape), rtol=0, atol=1e-12)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_centred_demosaic_cancels_a_radiance_gradient(layout):
    """An unpolarized radiance that changes linearly over the frame. Superpixel
    demosaicing reads the change as polarization, by the closed form
    ``I_a = s0(x_a) / 2`` at each sample's own position ``x_a`` (half a raw pixel off
    the block centre); centred demosaicing recovers ``s1 = s2 = 0`` and ``s0`` at the
    block centres exactly, away from the frame's border."""
    H, W = 12, 16
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    s0 = lambda u, v: 7.0 + 0.3 * u - 0.2 * v  # noqa: E731
    raw = s0(u, v) / 2
    angles = np.deg2rad(layout_angles_deg(layout))
    inner = (slice(1, -1), slice(1, -1))
    cu, cv = np.meshgrid(2 * np.arange(W // 2) + 0.5, 2 * np.arange(H // 2) + 0.5)
    got = stokes_from_polarizer_images(demosaic(raw, layout, "centred").images, angles)
    np.testing.assert_allclose(got[inner][..., 0], s0(cu, cv)[inner], atol=1e-12)
    np.testing.assert_allclose(got[inner][..., 1:], 0.0, atol=1e-12)
    # the naive per-sample reference for superpixel: each angle at its own position
    sp = demosaic(raw, layout, "superpixel").images
    cells = sorted((layout[r][c] % 180.0, r, c) for r in range(2) for c in range(2))
    ref = np.stack([s0(cu - 0.5 + c, cv - 0.5 + r) / 2 for _, r, c in cells], -1)
    np.testing.assert_allclose(sp, ref, atol=1e-12)
    false = stokes_from_polarizer_images(sp, angles)[..., 1:]
    # the false polarization it makes: 0.255 (|∇s0| / √2) for the two layouts whose
    # orthogonal pairs sit on diagonals, 0.141 for the third; a DoLP of 2–4 %
    assert np.hypot(*np.moveaxis(false, -1, 0)).min() > 0.1


@pytest.mark.parametrize("layout", [*LAYOUTS, ((0, 30), (90, 120))])  # and angles not 45° apart
def test_centred_is_the_block_mean_of_bilinear_with_the_blocks_own_s0(layout):
    """Away from the border, centred demosaicing's ``s1, s2`` are those of the mean
    over each 2×2 block of bilinear demosaicing's four values (an independent
    construction of the same interpolant), and its ``s0`` is superpixel's, for any
    frame."""
    raw = np.random.default_rng(3).normal(size=(10, 14))
    d = demosaic(raw, layout, "centred")
    c = stokes_from_polarizer_images(d.images, d.angles_rad)
    b = demosaic(raw, layout, "bilinear").images.reshape(5, 2, 7, 2, 4).mean(axis=(1, 3))
    b = stokes_from_polarizer_images(b, d.angles_rad)
    sp = stokes_from_polarizer_images(demosaic(raw, layout, "superpixel").images, d.angles_rad)
    np.testing.assert_allclose(c[1:-1, 1:-1, 1:], b[1:-1, 1:-1, 1:], atol=1e-12)
    np.testing.assert_allclose(c[..., 0], sp[..., 0], atol=1e-12)  # everywhere


def test_sample_mosaic_keeps_each_pixels_own_angle():
    rng = np.random.default_rng(1)
    layout = LAYOUTS[0]
    images = rng.random((6, 8, 4))
    raw = sample_mosaic(images, layout)
    order = layout_angles_deg(layout)
    for v in range(6):  # naive reference: the angle of the micro-polarizer at (v, u)
        for u in range(8):
            k = order.index(layout[v % 2][u % 2] % 180.0)
            assert raw[v, u] == images[v, u, k]


def _plane(size_m: float = 0.6) -> trimesh.Trimesh:
    """A square through (0, 0, 0.05) tilted 50° about x, facing the camera of
    :func:`_camera` (zenith ~66°): one normal everywhere."""
    h = size_m / 2
    v = np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])
    c, s = np.cos(np.deg2rad(50)), np.sin(np.deg2rad(50))
    v = v @ np.array([[1, 0, 0], [0, c, s], [0, -s, c]]).T + [0, 0, 0.05]
    return trimesh.Trimesh(v, [[0, 2, 1], [0, 3, 2]], process=False)


def _camera(config: SimConfig):
    from tpmvs.geometry import Camera

    R, t = look_at((0.0, -0.6, 0.35), (0.0, 0.0, 0.05), up=(0, 0, 1))
    s = config.sensor
    return Camera(s.K, R, t, s.width, s.height)


def test_mosaic_frame_is_the_rotating_render_sampled_per_subpixel():
    mesh, config = _plane(), _config()
    caster, raw_cam = MeshCaster(mesh), _camera(config)
    frame, clean, _ = raw_mosaic_frame(caster, raw_cam, config, None)
    rotating = dataclasses.replace(
        config, thermal_mosaic=False, angles_deg=tuple(layout_angles_deg(config.mosaic_layout))
    )
    full = render_thermal_view(caster, raw_cam, rotating, None).images  # (H, W, 4)
    order = layout_angles_deg(config.mosaic_layout)
    ref = np.empty(frame.shape)
    for v in range(frame.shape[0]):
        for u in range(frame.shape[1]):
            ref[v, u] = full[v, u, order.index(config.mosaic_layout[v % 2][u % 2] % 180.0)]
    np.testing.assert_allclose(frame, ref, rtol=1e-6)
    assert np.array_equal(frame, clean)


def test_flat_plane_mosaic_equals_the_rotating_polarizer():
    """Away from the plane's border, the superpixel Stokes equal the rotating
    polarizer's at the super-pixel centre within the first-order bound: each of the
    four samples is half a raw pixel off in u and in v, so ``s1 = I0 − I90`` is off
    by at most ``D(I0) + D(I90)`` (D: the largest change of that image between raw
    neighbours), ``s2`` by ``D(I45) + D(I135)``, ``s0`` by half the sum of all four."""
    mesh, config = _plane(), _config()
    caster, raw_cam = MeshCaster(mesh), _camera(config)
    view = render_mosaic_view(caster, raw_cam, config, None)
    out_cam = output_camera(raw_cam, config)
    assert (out_cam.width, out_cam.height) == (SMALL.width // 2, SMALL.height // 2)
    ref = render_thermal_view(caster, out_cam, dataclasses.replace(config, netd_K=0.0), None)
    assert np.array_equal(view.mask, ref.mask)
    inner = ndimage.binary_erosion(ref.mask, iterations=2)
    assert inner.sum() > 1000
    full = render_thermal_view(caster, raw_cam, config, None).images.astype(np.float64)
    D = np.max([np.abs(np.diff(full, axis=a)).reshape(-1, 4).max(0) for a in (0, 1)], axis=0)
    bound = np.array([D.sum() / 2, D[0] + D[2], D[1] + D[3]])  # angles 0, 45, 90, 135
    err = np.abs(view.stokes - ref.stokes)[inner].max(axis=0)
    assert np.all(err <= bound), (err, bound)
    # the plane is polarized (DoLP ~2.5 %) far beyond that bound
    assert np.hypot(*ref.stokes[inner][:, 1:].T).min() > 20 * bound[1:].max()


def test_ifov_error_appears_at_edges_only():
    """A sphere: the superpixel Stokes against one ray per output pixel (the naive
    per-pixel reference). Large errors only where a super-pixel's four sub-pixel
    rays do not all hit the object (or beside such pixels)."""
    mesh = load_object("sphere", size_m=0.1)
    config = _config(reflect_self=False)
    caster, raw_cam = MeshCaster(mesh), thermal_cameras(mesh, config)[0]
    view = render_mosaic_view(caster, raw_cam, config, None)
    out_cam = output_camera(raw_cam, config)
    ref = render_thermal_view(caster, out_cam, dataclasses.replace(config, netd_K=0.0), None)
    _, _, full = raw_mosaic_frame(caster, raw_cam, config, None)
    blocks = full.mask.reshape(out_cam.height, 2, out_cam.width, 2)
    mixed = blocks.any(axis=(1, 3)) & ~blocks.all(axis=(1, 3))
    edge = ndimage.binary_dilation(mixed)
    err = np.abs(view.stokes - ref.stokes).max(axis=-1) / ref.stokes[..., 0]
    on = ref.mask
    assert mixed.sum() > 10 and (on & ~edge).sum() > 100
    assert err[on & edge].max() > 0.05  # the IFOV error: a few % of s0 at the contour
    assert err[on & ~edge].max() < 0.2 * err[on & edge].max()
    assert np.median(err[on & ~edge]) < 0.05 * np.median(err[on & mixed])


@pytest.mark.parametrize("method", ["bilinear", "centred"])
def test_simulated_mosaic_scene_validates(tmp_path, method):
    from tpmvs.data import load_scene, validate_scene
    from tpmvs.simulate import simulate_scene

    mesh = load_object("sphere", size_m=0.1)
    config = _config(n_views=2, netd_K=0.04, mosaic_demosaic=method, counts14=True)
    simulate_scene(mesh, tmp_path / "s", config, progress=False)
    scene = load_scene(tmp_path / "s")
    th = scene.thermal
    f = 1 if method == "bilinear" else 2
    assert (th.width, th.height) == (SMALL.width // f, SMALL.height // f)
    assert th.meta["mosaic"]["demosaic"] == method
    np.testing.assert_allclose(np.rad2deg(th.angles_rad), [0, 45, 90, 135])
    assert validate_scene(tmp_path / "s") == []


@pytest.mark.parametrize(
    "change, fault",
    [
        ({"layout": [[0, 0], [90, 45]]}, "mosaic.layout: needs 4 different angles"),
        ({"layout": [[0, 45, 90, 135]]}, "mosaic.layout: must be 2×2"),
        ({"layout": "IMX999"}, "mosaic.layout: unknown layout"),
        ({"demosaic": "nearest"}, "mosaic.demosaic must be one of"),
        ({"raw_width": 97}, "raw_width and raw_height must be even"),
        ({"raw_width": 2 * SMALL.width}, "demosaiced by superpixel gives"),
    ],
)
def test_bad_mosaic_entry_gives_one_clear_error(tmp_path_factory, change, fault):
    from tpmvs.data import validate_scene
    from tpmvs.simulate import simulate_scene

    base = tmp_path_factory.getbasetemp() / "mosaic_scene"
    if not base.exists():
        simulate_scene(load_object("sphere", size_m=0.1), base, _config(), progress=False)
    scene = tmp_path_factory.mktemp("bad") / "s"
    shutil.copytree(base, scene)
    meta = json.loads((scene / "scene.json").read_text())
    meta["modalities"]["thermal"]["mosaic"] |= change
    (scene / "scene.json").write_text(json.dumps(meta))
    problems = validate_scene(scene)
    assert len(problems) == 1, problems
    assert problems[0].path.name == "scene.json" and fault in problems[0].fault


def test_angles_that_disagree_with_the_layout_are_an_error(tmp_path):
    from tpmvs.data.mosaic import check_mosaic_entry
    from tpmvs.data.problems import Reporter

    rep = Reporter(strict=False)
    entry = {
        "polarizer_angles_deg": [0, 60, 90, 135],
        "mosaic": {"layout": [[90, 45], [135, 0]], "demosaic": "bilinear"}
        | {"raw_width": 8, "raw_height": 6},
    }
    check_mosaic_entry(entry, 8, 6, "modalities.thermal", tmp_path / "scene.json", rep)
    assert [p.fault for p in rep.problems] == [
        "modalities.thermal.polarizer_angles_deg [0, 60, 90, 135] are not the angles of "
        "modalities.thermal.mosaic.layout [[90.0, 45.0], [135.0, 0.0]]"
    ]


def test_config_refuses_bad_layouts_and_odd_sensors():
    with pytest.raises(InputError, match="mosaic_layout: needs 4 different angles"):
        _config(mosaic_layout=((0, 90), (90, 45)))
    with pytest.raises(InputError, match="mosaic_demosaic: must be one of"):
        _config(mosaic_demosaic="cubic")
    with pytest.raises(InputError, match="even width and height"):
        _config(sensor=Sensor(width=95, height=80))
    assert parse_layout("IMX250MZR") == ((90.0, 45.0), (135.0, 0.0))


def _thermal_mosaic_capture(root, layout) -> np.ndarray:
    """One view of a thermal mosaic camera: two raw frames, a shutter frame."""
    rng = np.random.default_rng(0)
    stokes = np.stack([np.full((6, 8), 900.0), np.full((6, 8), 40.0), np.full((6, 8), -25.0)], -1)
    angles = np.deg2rad(layout_angles_deg(layout))
    raw = sample_mosaic(
        polarizer_images_from_stokes(np.repeat(np.repeat(stokes, 2, 0), 2, 1), angles), layout
    )
    offset = 7000.0 + rng.normal(0, 20, raw.shape)
    (root / "views/000/thermal").mkdir(parents=True)
    for k in range(2):
        tifffile.imwrite(root / f"views/000/thermal/frame_{k}.tiff", (raw + offset).astype("f4"))
    tifffile.imwrite(root / "views/000/thermal/shutter_0.tiff", offset.astype("f4"))
    meta = {
        "format": "tpmvs-capture/1",
        "views": 1,
        "thermal": {"kind": "mosaic", "layout": [list(r) for r in layout]},
        "poses": [np.eye(4).tolist()],
    }
    (root / "capture.json").write_text(json.dumps(meta))
    return stokes


def test_capture_thermal_mosaic_is_demosaiced_after_offsets(tmp_path):
    from tpmvs.capture import preprocess as P
    from tpmvs.capture.layout import load_capture

    layout = ((0, 45), (135, 90))
    stokes = _thermal_mosaic_capture(tmp_path, layout)
    capture = load_capture(tmp_path)
    assert capture.thermal.kind == "mosaic"
    assert capture.thermal.demosaic == "centred"  # the thermal camera's default
    images, angles = P.thermal_frames(capture, 0, P.Radiometry(), (8, 6))
    np.testing.assert_allclose(np.rad2deg(angles), [0, 45, 90, 135])
    got = stokes_from_polarizer_images(images, angles)
    np.testing.assert_allclose(got, stokes, rtol=0, atol=1e-3)
    with pytest.raises(SceneError, match="differs from the calibrated"):
        P.thermal_frames(capture, 0, P.Radiometry(), (16, 12))


@pytest.mark.parametrize(
    "thermal, fault",
    [
        ({"kind": "mosaic", "layout": [[0, 45], [90, 90]]}, "thermal.layout: needs 4 different"),
        ({"kind": "mosaic", "layout": "FLIR"}, "thermal.layout: unknown layout 'FLIR'"),
        ({"kind": "mosaic", "demosaic": "cubic"}, "thermal.demosaic: must be one of"),
    ],
)
def test_capture_json_bad_thermal_mosaic_names_the_file(tmp_path, thermal, fault):
    from tpmvs.capture.layout import load_capture

    (tmp_path / "views/000").mkdir(parents=True)
    meta = {"format": "tpmvs-capture/1", "views": 1, "thermal": thermal}
    (tmp_path / "capture.json").write_text(json.dumps(meta))
    with pytest.raises(SceneError) as e:
        load_capture(tmp_path)
    assert e.value.path.name == "capture.json" and fault in e.value.fault
    assert "\n" not in str(e.value)


def test_cli_mosaic_options(tmp_path, capsys):
    from tpmvs.cli.main import main

    assert main(["simulate", "sphere", str(tmp_path / "a"), "--demosaic", "bilinear"]) == 1
    assert (
        "--demosaic: describes the mosaic camera: add --thermal-mosaic" in capsys.readouterr().err
    )
    args = ["simulate", "sphere", str(tmp_path / "b"), "--thermal-mosaic", "--mosaic-layout"]
    assert main([*args, "0", "45", "90", "0"]) == 1
    assert "--mosaic-layout: needs 4 different angles" in capsys.readouterr().err


def test_superpixel_camera_looks_through_the_block_centres():
    from tpmvs.geometry import pixel_rays

    config = _config()
    raw = _camera(config)
    out = output_camera(raw, config)
    uv = np.array([[0.0, 0.0], [3.0, 7.0], [out.width - 1.0, out.height - 1.0]])
    _, d_out = pixel_rays(uv, out.K, out.R, out.t)
    _, d_raw = pixel_rays(2 * uv + 0.5, raw.K, raw.R, raw.t)  # centre of raw 2u..2u+1
    np.testing.assert_allclose(d_out, d_raw, atol=1e-12)
    bilinear = dataclasses.replace(config, mosaic_demosaic="bilinear")
    assert output_camera(raw, bilinear) is raw


def test_cli_mosaic_default_gives_the_default_image_size(tmp_path):
    from tpmvs.cli.main import main
    from tpmvs.data import load_scene

    out = tmp_path / "m"
    assert (
        main(["simulate", "sphere", str(out), "--thermal-mosaic", "--views", "1", "--quiet"]) == 0
    )
    th = load_scene(out).thermal
    assert (th.width, th.height) == (320, 256)  # super-pixels of a 640x512 raw sensor
    assert th.meta["mosaic"] == {
        "layout": [[90.0, 45.0], [135.0, 0.0]],
        "demosaic": "centred",
        "raw_width": 640,
        "raw_height": 512,
    }
    np.testing.assert_allclose(th.cameras[0].K[0, 0], 1250.0)  # the Boson 320's 15 mm lens


@pytest.mark.parametrize("method", ["superpixel", "centred"])
def test_visible_mosaic_bit_depth_is_checked_on_the_raw_frame(tmp_path, method):
    """A raw frame within ``bits`` passes whatever the demosaicing (centred's
    interpolation may overshoot the sensor's range, the sensor's values do not); a
    frame beyond it is an error naming the file."""
    import cv2

    from tpmvs.capture import preprocess as P
    from tpmvs.capture.layout import load_capture

    rng = np.random.default_rng(0)
    raw = rng.integers(0, 256, (8, 10)).astype(np.uint16)
    raw[2:4, 2:4] = 255  # a saturated block beside dark ones: centred reaches 268 here
    (tmp_path / "views/000/visible").mkdir(parents=True)
    cv2.imwrite(str(tmp_path / "views/000/visible/000.png"), raw)
    meta = {
        "format": "tpmvs-capture/1",
        "views": 1,
        "thermal": {"kind": "angles"},
        "visible": {"kind": "mosaic", "bits": 8, "demosaic": method},
    }
    (tmp_path / "capture.json").write_text(json.dumps(meta))
    images, _ = P.visible_images(load_capture(tmp_path), 0, (5, 4))
    ref = demosaic(raw.astype(np.float64), method=method).images / 255
    np.testing.assert_allclose(images, ref, atol=1e-12)
    raw[0, 0] = 300
    cv2.imwrite(str(tmp_path / "views/000/visible/000.png"), raw)
    with pytest.raises(SceneError) as e:
        P.visible_images(load_capture(tmp_path), 0, (5, 4))
    assert e.value.path.name == "000.png" and "values up to 300 > 2^bits - 1 = 255" in e.value.fault
