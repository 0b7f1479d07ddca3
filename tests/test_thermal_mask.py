"""Thermal masks (``tpmvs.polarimetry.thermal_mask``): where the cut between room and
object falls, and a clean-up that keeps thin parts and real gaps.

Oracles: the coverage of each pixel by the object (the mean of 3×3 one-ray renders of
the simulator with shifted principal points; the simulator's own mask is coverage
≥ ½); closed-form shapes (a disk, a one-pixel rod, a slot, holes of known size);
Otsu's threshold from scikit-image. For the edge rule on Stokes images: the same
coverage, and closed-form emission images (Fresnel, Kirchhoff) of a sphere and a
disc facing the camera, 8×8 rays per pixel, whose coverage is known exactly."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from scipy import ndimage
from skimage.filters import threshold_otsu

from tpmvs.errors import InputError
from tpmvs.physics.emission import emission_dolp
from tpmvs.physics.fresnel import fresnel_rp, fresnel_rs
from tpmvs.polarimetry import thermal_mask
from tpmvs.polarimetry.mask import _edge, contrast, edge_coverage, fit_emission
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
    return view.stokes, np.mean(cover, axis=0)


def test_the_cut_follows_the_pixels_coverage_at_a_smooth_limb(limb):
    stokes, cover = limb
    s0 = stokes[..., 0]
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


def _emission(kind, eta=1.5, gradient=0.0, noise=0.002, h=100, w=110, r=40.0, ss=8):
    """Closed-form Kirchhoff emission of a sphere (a smooth limb) or of a disc facing
    the camera (a sharp rim) of radius ``r`` px, ``ss``² rays per pixel, in a room of
    radiance 1 (unpolarized); a fully covered pixel facing the camera reads 2, and
    ``gradient`` tilts the object's radiance by ±that share over its height. Returns
    the ``(H, W, 3)`` Stokes image and each pixel's coverage."""
    o = (np.arange(ss) + 0.5) / ss
    y = (np.arange(h)[:, None] + o).reshape(-1) - 48.3
    x = (np.arange(w)[:, None] + o).reshape(-1) - 53.7
    Y, X = np.meshgrid(y, x, indexing="ij")
    d2 = (X**2 + Y**2) / r**2
    inside = d2 < 1
    th = np.arcsin(np.sqrt(np.clip(d2, 0, 1))) if kind == "sphere" else np.zeros_like(d2)
    eps = 1 - (fresnel_rs(th, eta) + fresnel_rp(th, eta)) / 2
    f = inside * (1 + gradient * Y / r) * eps / (1 - ((eta - 1) / (eta + 1)) ** 2)
    p, phi = f * emission_dolp(th, eta), np.arctan2(Y, X)
    s = np.stack([1 + f, p * np.cos(2 * phi), p * np.sin(2 * phi)], -1)
    s = s.reshape(h, ss, w, ss, 3).mean((1, 3))
    cover = inside.reshape(h, ss, w, ss).mean((1, 3))
    return s + np.random.default_rng(0).normal(0, noise, s.shape), cover


def test_edge_coverage_reads_the_simulators_coverage(limb):
    """On the simulator's vase (Fresnel emission, the room's reflection, 3×3 rays),
    the coverage read from the emission DoLP matches the pixels' own."""
    stokes, cover = limb
    cut = thermal_mask(stokes[..., 0])
    est = edge_coverage(stokes, cut)
    edge = _edge(cut) & (cover > 0) & (cover < 1)
    err = np.abs(est[edge] - cover[edge])
    assert edge.sum() > 50 and np.median(err) < 0.03 and err.max() < 0.2
    truth = cover >= 0.5
    assert (thermal_mask(stokes) != truth).sum() <= (cut != truth).sum()


@pytest.mark.parametrize("eta", [1.3, 2.5])
def test_the_edge_follows_coverage_at_limbs_and_rims_alike(eta):
    """The cut in s0 drops a smooth limb's dark, mostly covered pixels and takes a
    sharp rim's bright, mostly uncovered ones; deciding the edge by coverage gets
    both. η is fitted from the sphere's own pixels, through a radiance gradient."""
    for kind in ("sphere", "disc"):
        stokes, cover = _emission(kind, eta, gradient=0.3)
        truth = cover >= 0.5
        cut, new = thermal_mask(stokes[..., 0]), thermal_mask(stokes)
        wrong_cut, wrong_new = (cut != truth).sum(), (new != truth).sum()
        side = cut < truth if kind == "sphere" else cut > truth  # how the cut errs
        assert side.sum() >= 0.9 * wrong_cut >= 0.9 * 20
        assert wrong_new <= 0.4 * wrong_cut
        # what is left wrong is covered close to the threshold
        assert np.all(np.abs(cover[new != truth] - 0.5) <= 0.2)
        est = edge_coverage(stokes, cut)
        edge = _edge(cut) & (cover > 0) & (cover < 1)
        assert np.median(np.abs(est[edge] - cover[edge])) < 0.05
    stokes, _ = _emission("sphere", eta, gradient=0.3)
    cut = thermal_mask(stokes[..., 0])
    interior = ndimage.binary_erosion(cut, np.ones((3, 3), bool))
    got, res = fit_emission(stokes[..., 0] - 1, np.hypot(stokes[..., 1], stokes[..., 2]), interior)
    assert abs(got - eta) <= 0.02 and res < 0.01
    # told η, the same mask
    np.testing.assert_array_equal(thermal_mask(stokes, eta=eta), thermal_mask(stokes))


def test_the_edge_rule_stands_down_without_emissions_polarization():
    """A Stokes image whose polarization is not emission's (random, as in a visible
    image) fits no η; the mask is then the cut in s0. Few interior pixels: the same."""
    stokes, _ = _emission("sphere")
    rng = np.random.default_rng(2)
    phi, dolp = rng.uniform(0, np.pi, stokes.shape[:2]), rng.uniform(0, 0.3, stokes.shape[:2])
    stokes[..., 1], stokes[..., 2] = (dolp * stokes[..., 0] * f(2 * phi) for f in (np.cos, np.sin))
    cut = thermal_mask(stokes[..., 0])
    assert edge_coverage(stokes, cut) is None
    np.testing.assert_array_equal(thermal_mask(stokes), cut)
    tiny, _ = _emission("sphere", r=3.0)
    np.testing.assert_array_equal(thermal_mask(tiny), thermal_mask(tiny[..., 0]))


def test_stokes_colder_objects_torch_and_bad_input():
    stokes, _ = _emission("sphere")
    m = thermal_mask(stokes)
    cold = stokes * [-1.0, 1.0, 1.0] + [3.0, 0.0, 0.0]  # darker than the room by as much
    np.testing.assert_array_equal(thermal_mask(cold, object_hotter=False), m)
    mt = thermal_mask(torch.tensor(stokes))
    assert isinstance(mt, torch.Tensor) and bool((mt.numpy() == m).all())
    for eta in (1.0, 0.5, True, "glass"):
        with pytest.raises(InputError, match="eta"):
            thermal_mask(stokes, eta=eta)
    bad = stokes.copy()
    bad[3, 4, 2] = np.nan
    with pytest.raises(InputError, match=r"s0.*1 non-finite"):
        thermal_mask(bad)
    with pytest.raises(InputError, match="s0"):
        thermal_mask(np.ones((8, 8, 4)))
    with pytest.raises(InputError, match="stokes"):
        edge_coverage(stokes[..., :2], m)
