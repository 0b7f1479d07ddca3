"""Thermal masks (``tpmvs.polarimetry.thermal_mask``): where the cut between room and
object falls, and a clean-up that keeps thin parts and real gaps.

Oracles: the coverage of each pixel by the object (the mean of 3×3 one-ray renders of
the simulator with shifted principal points; the simulator's own mask is coverage
≥ ½); closed-form shapes (a disk, a one-pixel rod, a slot, holes of known size);
Otsu's threshold from scikit-image."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from skimage.filters import threshold_otsu

from tpmvs.errors import InputError
from tpmvs.polarimetry import thermal_mask
from tpmvs.polarimetry.mask import contrast
from tpmvs.simulate import Sensor, SimConfig, load_object, thermal_cameras
from tpmvs.simulate.raycast import MeshCaster
from tpmvs.simulate.thermal import render_thermal_view

OLD = {"level": "otsu", "radius": 2, "max_hole": None}  # the rule before 0.3 was the default


def _scene(truth, noise=0.02, seed=0):
    rng = np.random.default_rng(seed)
    return 40.0 + 10.0 * truth + rng.normal(scale=noise, size=truth.shape)


def _disk(h=96, w=128, r=30):
    yy, xx = np.mgrid[:h, :w]
    return (yy - 50) ** 2 + (xx - 60) ** 2 < r**2


@pytest.fixture(scope="module")
def limb():
    """A smooth object's silhouette as a lens sees it: 3×3 rays per pixel, Fresnel
    emission falling towards the limb, the room's reflection; noise-free."""
    sensor = Sensor(width=80, height=64, pitch_um=48.0)
    cfg = SimConfig(n_views=2, sensor=sensor, netd_K=0.0, subpixels=3)
    mesh = load_object("vase", size_m=0.15)
    cam = thermal_cameras(mesh, cfg)[1]
    caster = MeshCaster(mesh)
    view = render_thermal_view(caster, cam, cfg)
    one = dataclasses.replace(cfg, subpixels=1)
    off = (np.arange(3) + 0.5) / 3 - 0.5
    cover = []
    for dv in off:
        for du in off:
            K = cam.K.copy()
            K[0, 2] -= du
            K[1, 2] -= dv
            cover.append(render_thermal_view(caster, dataclasses.replace(cam, K=K), one).mask)
    return view.stokes[..., 0], np.mean(cover, axis=0)


def test_the_cut_follows_the_pixels_coverage_at_a_smooth_limb(limb):
    s0, cover = limb
    truth = cover >= 0.5  # the simulator's mask: at least half the pixel's rays meet it
    new, old = thermal_mask(s0), thermal_mask(s0, **OLD)
    wrong_new, wrong_old = (new != truth).sum(), (old != truth).sum()
    edge = (cover > 0) & (cover < 1)
    assert edge.sum() > 50
    # Otsu's half-way cut drops half-covered limb pixels: the object reads darker there
    assert (old < truth).sum() > 0.15 * (truth & edge).sum()
    assert wrong_new <= 0.5 * wrong_old
    # every disagreement left is a mixed pixel, and a nearly half-covered one
    assert not (new != truth)[~edge].any()
    assert np.all(np.abs(cover[new != truth] - 0.5) <= 0.25)
    # the contrast of a fully covered pixel is about 1, of the room 0
    c = contrast(s0)
    assert abs(np.median(c[cover == 1]) - 1) < 0.05 and abs(np.median(c[cover == 0])) < 1e-6


def test_thin_parts_and_real_gaps_survive():
    truth = _disk()  # x from 31 to 89 on row 50
    truth[50, 85:120] = True  # a rod one pixel wide, attached to the disk
    truth[49:52, 30:60] = False  # a slot 3 px wide cut into the disk from its left edge
    truth[60:62, 70:72] = False  # a hole of 4 px
    m = thermal_mask(_scene(truth))
    np.testing.assert_array_equal(m, truth)
    old = thermal_mask(_scene(truth), **OLD)
    assert not old[50, 92:120].any()  # the opening deleted the rod
    assert old[50, 35:55].all()  # the closing filled the slot
    assert old[60:62, 70:72].all()  # and every hole was filled


def test_dead_pixels_and_specks_are_cleaned_and_big_holes_kept():
    truth = _disk()
    img = _scene(truth)
    img[50, 60] -= 10.0  # a dead pixel inside: a 1-px hole, filled
    img[5:8, 110:113] += 10.0  # a warm speck elsewhere: a second component, dropped
    m = thermal_mask(img)
    np.testing.assert_array_equal(m, truth)
    ring = truth & ~_disk(r=10)  # a ring: its hole is 314 px, like a mug's handle
    assert (thermal_mask(_scene(ring)) == ring).all()
    assert thermal_mask(_scene(ring), max_hole=None)[50, 60]  # asked to fill every hole
    assert not thermal_mask(img, max_hole=0)[50, 60]
    assert thermal_mask(img, keep=2)[5:8, 110:113].all()


def test_colder_objects_torch_and_otsu():
    truth = _disk()
    img = _scene(truth, noise=0.3)
    m = thermal_mask(img)
    np.testing.assert_array_equal(thermal_mask(-img, object_hotter=False), m)
    mt = thermal_mask(torch.tensor(img))
    assert isinstance(mt, torch.Tensor) and bool((mt.numpy() == m).all())
    every = thermal_mask(img, level="otsu", radius=0, max_hole=0, keep=10**6)
    np.testing.assert_array_equal(every, img > threshold_otsu(img))
    # the levels are the two classes' medians: 0.5 cuts half-way between them
    b, o = np.median(img[~truth]), np.median(img[truth])
    np.testing.assert_array_equal(thermal_mask(img, level=0.5, keep=10**6, max_hole=0),
                                  img > b + 0.5 * (o - b))  # fmt: skip


@pytest.mark.parametrize(
    "kw, name",
    [({"level": 0.0}, "level"), ({"level": 1.0}, "level"), ({"level": "half"}, "level"),
     ({"level": True}, "level"), ({"radius": -1}, "radius"), ({"radius": 1.5}, "radius"),
     ({"keep": 0}, "keep"), ({"max_hole": -1}, "max_hole"), ({"max_hole": True}, "max_hole")],
)  # fmt: skip
def test_bad_parameters_are_named(kw, name):
    with pytest.raises(InputError, match=name):
        thermal_mask(_scene(_disk()), **kw)


def test_bad_images_are_named():
    for bad in (np.ones((8, 8)), np.ones(8), np.pad([[np.inf]], 3)):
        with pytest.raises(InputError, match="s0"):
            thermal_mask(bad)


def test_nothing_stands_out_of_pure_noise():
    rng = np.random.default_rng(0)
    for noise in (rng.uniform(0, 1, (64, 64)), rng.normal(0, 1, (64, 64))):
        assert not thermal_mask(noise).any()  # the caller names the empty mask
    # a faint object well above the noise still stands out: contrast 10σ
    truth = _disk()
    assert (thermal_mask(_scene(truth, noise=1.0, seed=3)) == truth).mean() > 0.98
    # an object hot at its foot and barely warm at its top still stands out
    ramp = 40.0 + truth * np.linspace(30.0, 2.0, truth.shape[0])[:, None]
    assert thermal_mask(ramp + np.random.default_rng(1).normal(0, 0.05, ramp.shape)).any()
