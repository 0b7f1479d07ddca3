"""``tpmvs polarimetry``: raw mosaics and polarizer images in, maps and Stokes out."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import tifffile

from tpmvs.cli.main import main
from tpmvs.polarimetry import (
    demosaic,
    mosaic,
    polarizer_images_from_stokes,
    stokes_from_polarizer_images,
)

RNG = np.random.default_rng(2)


def _stokes(h=12, w=16):
    s = np.zeros((h, w, 3))
    s[..., 0] = RNG.uniform(100, 200, (h, w))
    phi = RNG.uniform(0, np.pi, (h, w))
    s[..., 1] = 0.3 * s[..., 0] * np.cos(2 * phi)
    s[..., 2] = 0.3 * s[..., 0] * np.sin(2 * phi)
    return s


def test_images_at_angles(tmp_path):
    s = _stokes()
    angles = [10, 60, 110, 160]
    images = polarizer_images_from_stokes(s, np.deg2rad(angles)).astype(np.float32)
    paths = []
    for k, a in enumerate(angles):
        paths.append(str(tmp_path / f"im_{a:03d}.tiff"))
        tifffile.imwrite(paths[-1], images[..., k])
    out = tmp_path / "out"
    assert main(["polarimetry", *paths, "--angles", *map(str, angles), "--out", str(out)]) == 0
    data = np.load(out / "stokes.npz")
    np.testing.assert_allclose(data["stokes"], s, rtol=1e-5, atol=1e-3)
    np.testing.assert_allclose(data["angles_deg"], angles)
    for name in ("s0", "aolp", "dolp", "aolp_dolp"):
        img = cv2.imread(str(out / f"{name}.png"), cv2.IMREAD_UNCHANGED)
        assert img.shape[:2] == s.shape[:2]
    s0_png = cv2.imread(str(out / "s0.png"), cv2.IMREAD_UNCHANGED)
    assert s0_png.dtype == np.uint16
    lo, hi = s[..., 0].min(), s[..., 0].max()  # stretched linearly from min to max
    np.testing.assert_allclose(s0_png / 65535.0, (s[..., 0] - lo) / (hi - lo), atol=1e-4)


def test_raw_mosaic_with_mask(tmp_path):
    s = _stokes(20, 24)
    s[5:15, 6:18, 0] += 400.0  # a hot block
    quad = np.deg2rad([0, 45, 90, 135])
    raw = np.round(mosaic(polarizer_images_from_stokes(s, quad))).astype(np.uint16)
    cv2.imwrite(str(tmp_path / "raw.png"), raw)
    out = tmp_path / "out"
    argv = ["polarimetry", str(tmp_path / "raw.png"), "--mask", "hot"]
    assert main([*argv, "--out", str(out), "--method", "superpixel"]) == 0
    data = np.load(out / "stokes.npz")
    np.testing.assert_allclose(data["stokes"], s, atol=1.5)  # raw was rounded to integers
    m, block, grown = data["mask"], np.zeros((20, 24), bool), np.zeros((20, 24), bool)
    block[5:15, 6:18], grown[4:16, 5:19] = True, True
    assert m[6:14, 7:17].all() and not m[~grown].any()
    assert (m & block).sum() / (m | block).sum() > 0.85
    # the default demosaicing is centred: the library's, on the same frame
    assert main([*argv, "--out", str(tmp_path / "c")]) == 0
    d = demosaic(raw.astype(np.float64), method="centred")
    c = np.load(tmp_path / "c" / "stokes.npz")["stokes"]
    np.testing.assert_allclose(c, stokes_from_polarizer_images(d.images, d.angles_rad), atol=1e-6)


def test_mask_level_moves_the_cut(tmp_path, capsys):
    """``--mask-level``: a 3-px ring at 0.41–0.44 of the block's contrast (an
    unpolarized scene whose room varies by 20) is the object's at the default cut
    (0.3) and the room's at 0.6. At 0.6 the ring's pixels beside the block are edge
    pixels covered under ``EDGE_COVERAGE`` (their excess over the block's), so the
    edge rule leaves them out too."""
    s = np.zeros((22, 26, 3))
    s[..., 0] = RNG.uniform(140, 160, (22, 26))
    s[3:19, 4:22, 0] += 300.0  # the ring (and what lies inside it)
    s[6:16, 7:19, 0] += 400.0  # the block
    quad = np.deg2rad([0, 45, 90, 135])
    raw = np.round(mosaic(polarizer_images_from_stokes(s, quad))).astype(np.uint16)
    cv2.imwrite(str(tmp_path / "raw.png"), raw)
    argv = ["polarimetry", str(tmp_path / "raw.png"), "--mask", "hot"]
    assert main([*argv, "--out", str(tmp_path / "a")]) == 0
    assert "the cut in s0 alone (one raw mosaic" in capsys.readouterr().out
    assert main([*argv, "--out", str(tmp_path / "b"), "--mask-level", "0.6"]) == 0
    low, high = (np.load(tmp_path / k / "stokes.npz")["mask"] for k in "ab")
    ring, block = np.zeros((22, 26), bool), np.zeros((22, 26), bool)
    ring[3:19, 4:22], block[6:16, 7:19] = True, True
    np.testing.assert_array_equal(low, ring)
    np.testing.assert_array_equal(high, block)


def test_errors_name_the_file_or_option(tmp_path, capsys):
    a = tmp_path / "a.npy"
    np.save(a, np.ones((4, 4)))
    np.save(tmp_path / "b.npy", np.ones((4, 6)))
    out = str(tmp_path / "o")
    assert (
        main(
            [
                "polarimetry",
                str(a),
                str(tmp_path / "missing.png"),
                str(a),
                "--angles",
                "0",
                "60",
                "120",
                "--out",
                out,
            ]
        )
        == 1
    )
    assert "missing.png: no such file" in capsys.readouterr().err
    assert (
        main(
            [
                "polarimetry",
                str(a),
                str(tmp_path / "b.npy"),
                str(a),
                "--angles",
                "0",
                "60",
                "120",
                "--out",
                out,
            ]
        )
        == 1
    )
    assert "b.npy: size" in capsys.readouterr().err
    assert main(["polarimetry", str(a), str(a), str(a), "--out", out]) == 1
    assert "--angles" in capsys.readouterr().err
    assert (
        main(["polarimetry", str(a), str(a), str(a), "--angles", "0", "180", "90", "--out", out])
        == 1
    )
    assert "angles_rad" in capsys.readouterr().err


@pytest.mark.parametrize("shape", [(5, 4), (4, 4, 3)])
def test_bad_raw(tmp_path, capsys, shape):
    p = tmp_path / "raw.npy"
    np.save(p, np.ones(shape))
    assert main(["polarimetry", str(p), "--out", str(tmp_path / "o")]) == 1
    assert "raw" in capsys.readouterr().err


def test_images_behind_a_polarizer_decide_the_edge_by_coverage(tmp_path, capsys):
    """Four images behind a rotating polarizer: ``--mask hot`` is ``thermal_mask`` of
    their Stokes image, which differs from the cut in s0 at a smooth limb."""
    from test_thermal_mask import _emission
    from tpmvs.polarimetry import thermal_mask

    stokes, cover = _emission("sphere", eta=1.5)
    quad = np.deg2rad([0, 45, 90, 135])
    images = polarizer_images_from_stokes(stokes, quad)
    paths = []
    for k in range(4):
        paths.append(str(tmp_path / f"{k}.npy"))
        np.save(paths[-1], images[..., k])
    assert main(["polarimetry", *paths, "--angles", "0", "45", "90", "135", "--mask", "hot",
                 "--out", str(tmp_path / "o")]) == 0  # fmt: skip
    assert "covered, read from the emission DoLP (fitted eta 1.50)" in capsys.readouterr().out
    got = np.load(tmp_path / "o" / "stokes.npz")["mask"]
    s = np.load(tmp_path / "o" / "stokes.npz")["stokes"]
    np.testing.assert_array_equal(got, thermal_mask(s))
    truth = cover >= 0.5
    cut = thermal_mask(s[..., 0])
    assert (got != truth).sum() < (cut != truth).sum()
    # mask_edge.png: green where the edge rule added to the cut, red where it took away
    rgb = cv2.cvtColor(cv2.imread(str(tmp_path / "o" / "mask_edge.png")), cv2.COLOR_BGR2RGB)
    green, red = (rgb == (40, 220, 40)).all(-1), (rgb == (230, 40, 40)).all(-1)
    np.testing.assert_array_equal(green, got & ~cut)
    np.testing.assert_array_equal(red, cut & ~got)
    assert green.sum() > 10  # the sphere's dark limb pixels come back
