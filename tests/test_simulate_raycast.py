"""Ray casting: Embree against trimesh's own intersector and a closed-form sphere;
one-bounce self-reflection in concavities."""

from __future__ import annotations

import dataclasses
import sys

import numpy as np
import pytest

from tpmvs import physics
from tpmvs.simulate import Sensor, SimConfig, load_object, thermal_cameras
from tpmvs.simulate.raycast import MeshCaster
from tpmvs.simulate.scene import render_thermal


def random_rays(n, seed=0):
    rng = np.random.default_rng(seed)
    o = rng.normal(size=(n, 3))
    o = 0.5 * o / np.linalg.norm(o, axis=1, keepdims=True)
    target = rng.uniform(-0.06, 0.06, size=(n, 3)) + np.array([0.0, 0.0, 0.043])
    d = target - o
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


def test_fallback_intersector_warns_and_agrees_with_embree(monkeypatch):
    mesh = load_object("sphere", size_m=0.15)
    o, d = random_rays(300)
    fast = MeshCaster(mesh)
    monkeypatch.setitem(sys.modules, "trimesh.ray.ray_pyembree", None)  # import fails
    with pytest.warns(RuntimeWarning, match="embreex"):
        slow = MeshCaster(mesh)
    assert slow.backend == "triangle"
    a, b = fast.cast(o, d), slow.cast(o, d)
    assert 50 < a.hit.sum() < 300 and (a.hit == b.hit).mean() > 0.99
    both = a.hit & b.hit
    np.testing.assert_allclose(a.points[both], b.points[both], atol=1e-6)


def test_hits_lie_on_the_sphere_with_outward_normals():
    mesh = load_object("sphere", size_m=0.15)
    c, r = np.array([0, 0, 0.15 / (2 * np.sqrt(3))]), 0.15 / (2 * np.sqrt(3))
    o, d = random_rays(500, seed=1)
    h = MeshCaster(mesh).cast(o, d)
    # the icosphere's facets sit inside the true sphere by at most r(1 − cos(edge/2))
    dist = np.linalg.norm(h.points[h.hit] - c, axis=1)
    assert (dist <= r + 1e-9).all() and (dist > 0.999 * r).all()
    radial = (h.points[h.hit] - c) / dist[:, None]
    assert ((h.normals[h.hit] * radial).sum(-1) > np.cos(np.deg2rad(1.0))).all()
    assert ((h.normals[h.hit] * d[h.hit]).sum(-1) < 0).all()
    assert np.isnan(h.points[~h.hit]).all() and (h.part[~h.hit] == -1).all()


def test_vase_concavities_reflect_the_warm_object():
    mesh = load_object("vase", size_m=0.15)
    cfg = SimConfig(n_views=1, sensor=Sensor(80, 64, 48.0), netd_K=0.0, elevation_deg=35.0)
    cams = thermal_cameras(mesh, cfg)
    on = render_thermal(mesh, cams, cfg, progress=False)
    off = render_thermal(mesh, cams, dataclasses.replace(cfg, reflect_self=False), progress=False)
    excess = (on["stokes"][0, ..., 0] - off["stokes"][0, ..., 0]).astype(np.float64)
    changed = np.abs(excess) > 1e-4
    assert changed.sum() > 10 and (excess[changed] > 0).all()  # warmer than the environment
    # the most it can add: grazing reflectance 1 times B(T_obj) − B(T_env)
    dL = physics.band_radiance(cfg.t_object_K) - physics.band_radiance(cfg.t_env_K)
    assert excess.max() < dL
