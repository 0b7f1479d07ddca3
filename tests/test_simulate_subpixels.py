"""Sub-pixel rays of the thermal simulator (``SimConfig.subpixels``). Oracle: a pixel of
an s×s render is the mean of s² one-ray renders whose principal points are shifted by
the sub-pixel offsets (the same rays, built another way)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tpmvs import physics
from tpmvs.errors import InputError
from tpmvs.simulate import Sensor, SimConfig, load_object, thermal_cameras
from tpmvs.simulate.raycast import MeshCaster
from tpmvs.simulate.thermal import render_thermal_view

SMALL = Sensor(width=40, height=32, pitch_um=96.0)
CFG = SimConfig(n_views=2, sensor=SMALL, netd_K=0.0)


@pytest.fixture(scope="module")
def setup():
    mesh = load_object("vase", size_m=0.15)
    cam = thermal_cameras(mesh, CFG)[1]
    return MeshCaster(mesh), cam


def _shifted(cam, du, dv):
    K = cam.K.copy()
    K[0, 2] -= du  # pixel u of the shifted camera looks along u + du of the original
    K[1, 2] -= dv
    return dataclasses.replace(cam, K=K)


def test_a_pixel_averages_its_sub_rays(setup):
    caster, cam = setup
    s = 3
    view = render_thermal_view(caster, cam, dataclasses.replace(CFG, subpixels=s))
    off = (np.arange(s) + 0.5) / s - 0.5
    subs = [render_thermal_view(caster, _shifted(cam, du, dv), CFG) for dv in off for du in off]
    want = np.mean([v.stokes for v in subs], axis=0)
    np.testing.assert_allclose(view.stokes, want, rtol=1e-4, atol=1e-6)  # embree: float32 hits
    np.testing.assert_allclose(view.images, np.mean([v.images for v in subs], axis=0), rtol=1e-5)
    cover = np.mean([v.mask for v in subs], axis=0)
    assert np.array_equal(view.mask, cover >= 0.5)
    mixed = (cover > 0) & (cover < 1)
    assert mixed.sum() > 20  # the silhouette's pixels
    room = physics.band_radiance(CFG.t_env_K, *CFG.band_m)
    body = np.max([v.stokes[..., 0] for v in subs], axis=0)
    s0 = view.stokes[..., 0][mixed]
    assert (s0 > room).all() and (s0 < body[mixed]).all()  # between the room and the object
    n = view.normals[view.mask]
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    assert np.isnan(view.normals[~view.mask]).all()


def test_one_subpixel_is_the_centre_ray_and_bad_values_are_named(setup):
    caster, cam = setup
    a = render_thermal_view(caster, cam, CFG)
    b = render_thermal_view(caster, _shifted(cam, 0.0, 0.0), dataclasses.replace(CFG, subpixels=1))
    assert np.array_equal(a.stokes, b.stokes) and np.array_equal(a.mask, b.mask)
    for bad in (0, 9, 2.5, True):
        with pytest.raises(InputError, match="subpixels"):
            SimConfig(subpixels=bad)
