"""Demosaicing (synthetic + the real IMX250MZR frame), thermal masks, colour maps."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from tpmvs.errors import InputError
from tpmvs.polarimetry import (
    IMX250MZR_LAYOUT,
    aolp,
    aolp_dolp_key,
    aolp_dolp_to_rgb,
    aolp_to_rgb,
    demosaic,
    dolp,
    dolp_scale,
    dolp_to_rgb,
    mosaic,
    polarization_legend,
    save_png,
    stokes_from_polarizer_images,
)

RNG = np.random.default_rng(9)
SHARED = Path(os.environ.get("TPMVS_SHARED", Path(__file__).resolve().parents[1].parent / "shared"))
REAL_FRAME = SHARED / "data" / "polarization" / "camera_IMX250MZR.png"


def test_demosaic_reads_the_layout():
    raw = np.arange(16, dtype=float).reshape(4, 4)
    d = demosaic(raw)
    np.testing.assert_allclose(np.rad2deg(d.angles_rad), [0, 45, 90, 135])
    # IMX250MZR: row 0 = 90°, 45°; row 1 = 135°, 0°
    np.testing.assert_array_equal(d.images[0, 0], [raw[1, 1], raw[0, 1], raw[0, 0], raw[1, 0]])
    assert d.images.shape == (2, 2, 4)
    images = RNG.uniform(size=(3, 5, 4))
    for layout in (IMX250MZR_LAYOUT, ((0, 45), (135, 90)), ((10, 55), (100, 145))):
        back = demosaic(mosaic(images, layout), layout)
        np.testing.assert_array_equal(back.images, images)


def test_bilinear_keeps_native_samples_and_matches_polanalyser_there():
    pa = pytest.importorskip("polanalyser", reason="polanalyser (test extra) is not installed")
    raw = RNG.integers(0, 256, (16, 20)).astype(np.uint8)
    full = demosaic(raw, method="bilinear").images
    assert full.shape == (16, 20, 4)
    theirs = pa.demosaicing(raw, pa.COLOR_PolarMono)  # [0°, 45°, 90°, 135°], full resolution
    for k, (r, c) in enumerate([(1, 1), (0, 1), (0, 0), (1, 0)]):
        np.testing.assert_array_equal(full[r::2, c::2, k], raw[r::2, c::2])
        inner = (slice(r + 2, -2, 2), slice(c + 2, -2, 2))  # polanalyser's border differs
        np.testing.assert_array_equal(theirs[k][inner], raw[inner])
    smooth = np.add.outer(np.arange(16.0), 2 * np.arange(20.0))  # linear: bilinear is exact
    np.testing.assert_allclose(
        demosaic(smooth, method="bilinear").images[2:-2, 2:-2, 0], smooth[2:-2, 2:-2]
    )


def test_demosaic_bad_input():
    with pytest.raises(InputError, match="raw"):
        demosaic(np.zeros((5, 4)))
    with pytest.raises(InputError, match="raw"):
        demosaic(np.zeros((2, 4, 4)))
    with pytest.raises(InputError, match="layout"):
        demosaic(np.zeros((4, 4)), layout=((0, 45), (90, 180)))
    with pytest.raises(InputError, match="method"):
        demosaic(np.zeros((4, 4)), method="magic")


@pytest.mark.skipif(not REAL_FRAME.exists(), reason=f"real frame absent: {REAL_FRAME}")
def test_real_imx250mzr_frame(tmp_path):
    raw = cv2.imread(str(REAL_FRAME), cv2.IMREAD_UNCHANGED)
    d = demosaic(raw)
    i0, i45, i90, i135 = np.moveaxis(d.images, -1, 0)
    # both pairs of crossed polarizers measure s0 (median offset of this sensor: 4 levels)
    assert np.median(np.abs((i0 + i90) - (i45 + i135))) <= 5.0
    s = stokes_from_polarizer_images(d.images, d.angles_rad)
    pa = pytest.importorskip("polanalyser", reason="polanalyser (test extra) is not installed")
    ref = pa.calcStokes(np.moveaxis(d.images, -1, 0), d.angles_rad)
    np.testing.assert_allclose(s, ref, atol=1e-9)
    out = save_png(tmp_path / "aolp_dolp.png", aolp_dolp_to_rgb(aolp(s), dolp(s)))
    assert cv2.imread(str(out)).shape == (*s.shape[:2], 3)


def test_colour_maps():
    a = np.array([0.0, np.pi / 2, np.pi - 1e-9, np.nan])
    rgb = aolp_to_rgb(a)
    np.testing.assert_allclose(rgb[0], [1, 0, 0], atol=1e-12)  # along +u: red
    np.testing.assert_allclose(rgb[1], [0, 1, 1], atol=1e-12)  # along +v: cyan
    np.testing.assert_allclose(rgb[2], rgb[0], atol=1e-6)  # cyclic with period π
    np.testing.assert_allclose(rgb[3], 0.0)
    g = dolp_to_rgb(np.array([0.0, 0.05, 0.1, 0.5]), vmax=0.1)
    np.testing.assert_allclose(g[:, 0], [0, 0.5, 1, 1])
    np.testing.assert_allclose(g[:, 0], g[:, 2])
    both = aolp_dolp_to_rgb(np.full(2, np.pi / 2), np.array([0.05, 0.1]), vmax=0.1)
    np.testing.assert_allclose(both, [[0, 0.5, 0.5], [0, 1, 1]], atol=1e-12)
    masked = aolp_to_rgb(np.zeros(2), mask=np.array([True, False]))
    np.testing.assert_allclose(masked, [[1, 0, 0], [0, 0, 0]])


def test_colour_key_is_drawn_in_image_axes():
    size = 101
    key, c = aolp_dolp_key(size), (size - 1) // 2
    for deg in (0, 30, 45, 90, 135, 160):
        a = np.deg2rad(deg)
        # a line at AoLP a, from +u towards +v (v down), meets the rim at (u, v) below
        u, v = c + 0.9 * c * np.cos(a), c + 0.9 * c * np.sin(a)
        px = key[round(v), round(u)]
        want = aolp_dolp_to_rgb(np.array([a]), np.array([0.9]), vmax=1.0)[0]
        np.testing.assert_allclose(px, want, atol=0.06)
        # the opposite direction is the same polarization (period π)
        np.testing.assert_allclose(key[round(2 * c - v), round(2 * c - u)], px, atol=0.06)
    np.testing.assert_allclose(key[c, c], 0.0)  # DoLP 0 at the centre
    np.testing.assert_allclose(key[0, 0], 0.0)  # outside the disc


def test_dolp_scale_and_legend():
    d = np.linspace(0.0, 1.0, 101)
    assert dolp_scale(d) == pytest.approx(np.percentile(d, 99))
    assert dolp_scale(d, 0.2) == 0.2
    assert dolp_scale(np.array([np.nan, 0.0])) == 1.0  # nothing to scale by
    legend = polarization_legend(0.2)
    assert legend.dtype == np.uint8 and legend.shape[0] == 160 and legend.max() == 255
    with pytest.raises(InputError, match="vmax"):
        polarization_legend(0.0)


def test_save_png_round_trip(tmp_path):
    rgb = np.zeros((4, 5, 3))
    rgb[..., 0] = 1.0  # red
    p = save_png(tmp_path / "sub" / "red.png", rgb)
    back = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(back[0, 0], [0, 0, 255])  # OpenCV reads BGR
    grey = RNG.uniform(size=(6, 7))
    back16 = cv2.imread(str(save_png(tmp_path / "g.png", grey, bits=16)), cv2.IMREAD_UNCHANGED)
    assert back16.dtype == np.uint16
    np.testing.assert_allclose(back16 / 65535.0, grey, atol=1 / 65535)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["g.png", "sub"]
    with pytest.raises(InputError, match="bits"):
        save_png(tmp_path / "x.png", grey, bits=12)
