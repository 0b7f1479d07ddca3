"""Calibration and turntable poses on synthetic captures rendered with OpenCV at
known poses (blur, noise, lens distortion; thermal board at 320×256).

Oracles: the generator's ground truth (intrinsics, stereo extrinsics, board
poses) and ``cv2.projectPoints`` of the board points.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tpmvs.capture import synthetic as S
from tpmvs.capture.boards import BoardSpec, detect_board
from tpmvs.capture.calibration import calibrate_intrinsics
from tpmvs.capture.layout import load_capture, read_image
from tpmvs.capture.rig import calibrate_capture, load_calibration, save_calibration
from tpmvs.capture.synth_render import SampleGrid, board_texture, render_texture
from tpmvs.capture.turntable import MarkerBoard, compose_stereo, estimate_turntable
from tpmvs.errors import InputError, SceneError


def _cache(request, tmp_path_factory):
    cache = getattr(request.config, "cache", None)
    return cache.mkdir("tpmvs-capture") if cache else tmp_path_factory.mktemp("capture")


@pytest.fixture(scope="module")
def synth(request, tmp_path_factory):
    root, truth = S.cached_synthetic_capture(
        _cache(request, tmp_path_factory), n_views=6, n_calib=8, n_frames=2
    )
    return root, truth


@pytest.fixture(scope="module")
def rig(synth):
    return calibrate_capture(load_capture(synth[0]))


@pytest.fixture(scope="module")
def grid():
    K = S.K_T * [[2, 1, 2], [1, 2, 2], [1, 1, 1]]  # the thermal lens on a 640x512 sensor
    return SampleGrid(K, S.D_T, 640, 512, ss=2)


def _rot_deg(A, B):
    return np.rad2deg(Rotation.from_matrix(A @ B.T).magnitude())


@pytest.mark.parametrize(
    "board",
    [
        BoardSpec("checkerboard", 6, 9, 0.03),
        BoardSpec("circles", 5, 7, 0.03),
        BoardSpec("circles_asymmetric", 11, 4, 0.02),
    ],
    ids=lambda b: b.kind,
)
@pytest.mark.parametrize("hot", [False, True], ids=["dark-holes", "hot-holes"])
def test_detection_matches_projected_board_points(board, hot, grid):
    K, dist = grid.K, grid.dist
    tex, margin = board_texture(board, S.PPM, 0.02)
    rng = np.random.default_rng(1)
    R, t = S._board_pose(rng, board, 0.55)
    img = render_texture(grid, tex, margin, S.PPM, R, t, outside=0.5)
    img = S._finish(1.0 - img if hot else img, rng, 0.01)
    pts = detect_board(img, board)
    assert pts is not None
    import cv2

    uv = cv2.projectPoints(board.object_points(), cv2.Rodrigues(R)[0], t, K, dist)[0][:, 0]
    if board.kind == "checkerboard" and np.abs(pts - uv).max() > 5:
        pts = pts[::-1]  # a checkerboard is found up to a half turn: the same plane
    assert np.abs(pts - uv).max() < 0.35


def test_circles_found_on_a_board_with_a_heater_hot_spot():
    import cv2

    grid = SampleGrid(S.K_T, S.D_T, 320, 256, ss=2)
    tex, margin = board_texture(S.THERMAL_BOARD, S.PPM, 0.02)
    v, u = np.mgrid[0:256, 0:320]
    hot = np.exp(-((u - 100) ** 2 + (v - 90) ** 2) / (2 * 70**2))
    rng = np.random.default_rng(3)
    for _ in range(6):
        R, t = S._board_pose(rng, S.THERMAL_BOARD, 0.62)
        holes = 1 - render_texture(grid, tex, margin, S.PPM, R, t, outside=1.0)
        raw = S._finish(7200 + 1500 * hot + 600 * holes * (0.5 + hot), rng, 12.0)
        pts = detect_board(raw, S.THERMAL_BOARD)
        assert pts is not None
        obj = S.THERMAL_BOARD.object_points()
        uv = cv2.projectPoints(obj, cv2.Rodrigues(R)[0], t, S.K_T, S.D_T)[0][:, 0]
        assert np.abs(pts - uv).max() < 0.35  # 0.7 px if searched without flattening


def test_intrinsics_within_one_percent(synth, rig):
    _, truth = synth
    for cal, K in ((rig.thermal, truth["K_thermal"]), (rig.visible, truth["K_visible"])):
        assert not cal.rejected
        np.testing.assert_allclose(np.diag(cal.K)[:2], np.diag(K)[:2], rtol=0.01)
        np.testing.assert_allclose(cal.K[:2, 2], K[:2, 2], atol=3.0)
        assert cal.rms_px < 0.2
    assert (rig.thermal.width, rig.thermal.height) == (320, 256)


def test_stereo_translation_within_one_mm(synth, rig):
    _, truth = synth
    assert np.linalg.norm(rig.stereo.t_s - truth["t_s"]) < 1e-3
    assert _rot_deg(rig.stereo.R_s, truth["R_s"]) < 0.2


def test_calibration_json_round_trip(rig, tmp_path):
    save_calibration(tmp_path / "calibration.json", rig)
    back = load_calibration(tmp_path / "calibration.json")
    np.testing.assert_array_equal(back.thermal.K, rig.thermal.K)
    np.testing.assert_array_equal(back.stereo.t_s, rig.stereo.t_s)
    assert back.visible.per_image_rms_px == rig.visible.per_image_rms_px


def _thermal_set(synth, n):
    root, _ = synth
    files = sorted((root / "calibration" / "thermal").glob("*.tiff"))[:n]
    return [(str(p), read_image(p)) for p in files]


def test_board_not_found_is_listed_not_fatal(synth):
    images = [*_thermal_set(synth, 5), ("blank.tiff", np.full((256, 320), 7000.0))]
    with pytest.warns(UserWarning, match="blank.tiff"):
        cal = calibrate_intrinsics(images, S.THERMAL_BOARD)
    assert cal.rejected == ["blank.tiff"]
    assert "blank.tiff" not in cal.per_image_rms_px and len(cal.per_image_rms_px) == 5


def test_too_few_boards_names_the_images(synth):
    blanks = [(f"blank{k}.tiff", np.full((256, 320), 7000.0)) for k in range(3)]
    with pytest.warns(UserWarning), pytest.raises(SceneError, match=r"blank0\.tiff.*blank2\.tiff"):
        calibrate_intrinsics(_thermal_set(synth, 2) + blanks, S.THERMAL_BOARD)


def test_mixed_image_sizes_name_the_file(synth):
    images = [*_thermal_set(synth, 3), ("small.tiff", np.zeros((240, 320)))]
    with pytest.raises(SceneError, match=r"small\.tiff"):
        calibrate_intrinsics(images, S.THERMAL_BOARD)


def test_mosaic_cameras_detect_on_the_demosaiced_grey_image():
    from tpmvs.capture.layout import CameraSpec
    from tpmvs.capture.rig import grey_for_detection
    from tpmvs.polarimetry import mosaic

    img = np.random.default_rng(0).uniform(0, 255, (24, 32))
    raw = mosaic(np.repeat(img[..., None], 4, axis=-1))  # unpolarized light
    assert raw.shape == (48, 64)
    grey = grey_for_detection(CameraSpec("visible", "mosaic"), raw)
    np.testing.assert_allclose(grey, img)


def test_bad_board_entry():
    with pytest.raises(InputError, match="kind"):
        BoardSpec.from_dict({"kind": "hexagons", "rows": 3, "cols": 4, "spacing_m": 0.1})


def _markers(synth):
    root, _ = synth
    files = [root / "views" / f"{i:03d}" / "markers.png" for i in range(6)]
    return [(str(p), read_image(p).astype(np.uint8)) for p in files]


@pytest.fixture(scope="module")
def turntable(synth, rig):
    return estimate_turntable(_markers(synth), S.MARKERS, rig.visible.K, rig.visible.dist)


def test_turntable_poses_within_tolerance(synth, turntable):
    _, truth = synth
    for i in range(6):
        assert _rot_deg(turntable.board_R[i], truth["board_R"][i]) < 0.2
        assert np.linalg.norm(turntable.board_t[i] - truth["board_t"][i]) < 1e-3
    np.testing.assert_allclose(turntable.angles_deg, truth["turntable_deg"], atol=0.05)
    assert turntable.rms_px < 0.5


def test_turntable_poses_share_one_axis(turntable):
    # the world frame has z on the axis: camera centres lie on one horizontal circle
    centres = -np.einsum("nji,nj->ni", turntable.R, turntable.t)
    assert np.ptp(centres[:, 2]) < 1e-9
    assert np.ptp(np.linalg.norm(centres[:, :2], axis=1)) < 1e-9
    assert centres[0, 2] > 0  # cameras above the turntable: world z up
    rv = Rotation.from_matrix(np.einsum("ji,njk->nik", turntable.R[0], turntable.R[1:])).as_rotvec()
    axes = rv / np.linalg.norm(rv, axis=1, keepdims=True)
    np.testing.assert_allclose(np.abs(axes @ [0, 0, 1.0]), 1.0, atol=1e-9)


def test_thermal_poses_compose_the_stereo_extrinsics(synth, rig, turntable):
    _, truth = synth
    Rt, tt = compose_stereo(turntable.board_R, turntable.board_t, rig.stereo.R_s, rig.stereo.t_s)
    for i in range(6):
        R_true = truth["R_s"] @ truth["board_R"][i]
        t_true = truth["R_s"] @ truth["board_t"][i] + truth["t_s"]
        assert _rot_deg(Rt[i], R_true) < 0.2
        assert np.linalg.norm(tt[i] - t_true) < 2e-3
    x = np.random.default_rng(0).normal(size=(5, 3))  # x_th = R_s (R x + t) + t_s
    xv = np.einsum("ij,nj->ni", turntable.board_R[0], x) + turntable.board_t[0]
    xt = np.einsum("ij,nj->ni", rig.stereo.R_s, xv) + rig.stereo.t_s
    np.testing.assert_allclose(np.einsum("ij,nj->ni", Rt[0], x) + tt[0], xt, atol=1e-12)


def test_dictionary_matching_nothing_names_the_files(synth, rig):
    other = MarkerBoard("DICT_6X6_250", 5, 5, 0.03, 0.006)
    with pytest.raises(SceneError, match=r"DICT_6X6_250.*000/markers.png.*005/markers.png"):
        estimate_turntable(_markers(synth), other, rig.visible.K, rig.visible.dist)


def test_view_without_markers_is_named(synth, rig):
    images = _markers(synth)
    images[3] = ("views/003/markers.png", np.full_like(images[3][1], 128))
    with pytest.raises(SceneError, match=r"003/markers\.png"):
        estimate_turntable(images, S.MARKERS, rig.visible.K, rig.visible.dist)


def test_views_that_do_not_turn_are_refused(synth, rig):
    images = _markers(synth)[:1] * 3
    with pytest.raises(SceneError, match="turned only"):
        estimate_turntable(images, S.MARKERS, rig.visible.K, rig.visible.dist)


def test_unknown_dictionary_name():
    with pytest.raises(InputError, match="DICT_9X9"):
        MarkerBoard.from_dict({"dictionary": "DICT_9X9_50"})
