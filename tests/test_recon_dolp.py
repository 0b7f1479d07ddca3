"""The zenith term (``lambda_dolp``): the emitted DoLP against the paper's Eq. 17.

Oracles: :func:`tpmvs.physics.emission.emission_dolp` (Eq. 17 in θ, itself checked
against Kirchhoff and Mitsuba in the physics tests), a naive per-point loop for the
reduction, and a simulated sphere whose Stokes images come from the Fresnel
equations with the room reflected (the term must read its own normals back).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from tpmvs.errors import InputError
from tpmvs.physics.emission import emission_dolp
from tpmvs.recon.config import preset
from tpmvs.recon.losses import dolp_loss, emission_dolp_cos
from tpmvs.recon.methods import PixelBatch, Surface, TSCMethod
from tpmvs.render.views import ViewSet
from tpmvs.render.visibility import project_to_views
from tpmvs.simulate import Sensor, SimConfig, load_object, simulate_scene


@pytest.mark.parametrize("eta", [1.3, 1.5, 2.4])
def test_eq17_in_cos_is_the_physics_closed_form(eta):
    theta = np.linspace(0.0, np.pi / 2, 91)
    ours = emission_dolp_cos(torch.tensor(np.cos(theta)), eta).numpy()
    np.testing.assert_allclose(ours, emission_dolp(theta, eta), rtol=0, atol=1e-12)
    # finite slope at normal view, where d/dθ of arccos would blow up
    c = torch.tensor([1.0, 0.5], dtype=torch.float64, requires_grad=True)
    emission_dolp_cos(c, eta).sum().backward()
    assert torch.isfinite(c.grad).all()


def _naive(normals, to_cam, obs, vis, w, eta, gain):
    out = []
    for p in range(len(normals)):
        num = den = 0.0
        for v in range(to_cam.shape[1]):
            if vis[p, v] and w[p, v] > 0:
                th = np.arccos(np.clip(normals[p] @ to_cam[p, v], 0, 1))
                num += w[p, v] * (gain * emission_dolp(th, eta) - obs[p, v]) ** 2
                den += w[p, v]
        if den > 0:
            out.append(num / den)
    return float(np.mean(out))


def test_dolp_loss_is_its_definition_and_the_gain_is_least_squares():
    rng = np.random.default_rng(0)
    n = rng.normal(size=(5, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    to_cam = rng.normal(size=(5, 4, 3))
    to_cam /= np.linalg.norm(to_cam, axis=-1, keepdims=True)
    to_cam *= np.sign(np.einsum("pc,pvc->pv", n, to_cam))[..., None]  # all in front
    vis = rng.random((5, 4)) > 0.3
    vis[:, 0] = True
    w = rng.uniform(0.2, 1.0, (5, 4))
    true = emission_dolp(np.arccos(np.einsum("pc,pvc->pv", n, to_cam)), 1.5)
    obs = 0.6 * true + rng.normal(scale=1e-3, size=true.shape)
    T = torch.tensor
    fixed, g1 = dolp_loss(T(n), T(to_cam), T(obs), T(vis), 1.5, T(w), fit_gain=False)
    assert g1 == 1.0
    assert float(fixed) == pytest.approx(_naive(n, to_cam, obs, vis, w, 1.5, 1.0), rel=1e-10)
    fit, g = dolp_loss(T(n), T(to_cam), T(obs), T(vis), 1.5, T(w), fit_gain=True)
    m = true[vis]
    ww = w[vis]
    assert g == pytest.approx(float((ww * m * obs[vis]).sum() / (ww * m * m).sum()), rel=1e-10)
    assert g == pytest.approx(0.6, abs=0.02)
    assert float(fit) == pytest.approx(_naive(n, to_cam, obs, vis, w, 1.5, g), rel=1e-10)
    assert float(fit) < 0.05 * float(fixed)  # the level is taken out, the noise stays
    # views past max_zenith are left out: the naive loop over the views within it
    cos = np.einsum("pc,pvc->pv", n, to_cam)
    lim = np.radians(50.0)
    cut, _ = dolp_loss(T(n), T(to_cam), T(obs), T(vis), 1.5, T(w), False, max_zenith=lim)
    near = vis & (cos > np.cos(lim))
    assert 0 < near.sum() < vis.sum()
    assert float(cut) == pytest.approx(_naive(n, to_cam, obs, near, w, 1.5, 1.0), rel=1e-10)


@pytest.fixture(scope="module")
def sphere():
    cfg = SimConfig(n_views=8, sensor=Sensor(96, 80, 12.0 * 320 / 96), netd_K=0.0)
    return simulate_scene(load_object("sphere"), None, cfg)


def _surface_of(scene, views, tilt_deg=0.0, n_points=400):
    """GT points of the simulated sphere (normalised), their normals turned by
    ``tilt_deg`` towards +z, the projection and an exact visibility."""
    rng = np.random.default_rng(1)
    d = rng.normal(size=(n_points, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    mesh = load_object("sphere")
    c = mesh.bounds.mean(0)
    r = 0.5 * float(mesh.extents[0])
    x = torch.tensor((c + r * d - views.offset) / views.scale, dtype=views.K.dtype)
    n = torch.tensor(d, dtype=views.K.dtype)
    if tilt_deg:  # about tilt_deg on the walls, less towards the poles
        up = torch.tensor([0.0, 0.0, np.tan(np.radians(tilt_deg))], dtype=n.dtype)
        n = torch.nn.functional.normalize(n + up, dim=1)
    proj = project_to_views(x, views)
    to_cam = views.centers[None] - x[:, None]
    facing = (to_cam * torch.tensor(d, dtype=x.dtype)[:, None]).sum(-1) / to_cam.norm(dim=-1)
    vis = proj.in_view & (facing > 0.5)  # θ < 60°: bilinear lookups of the steep DoLP
    # near the limb overestimate it (convex), by 0.004 at 70° on these 96×80 images
    z = torch.zeros(n_points)
    return Surface(sel=z, points=x, gradients=n, normals=n, features=z, hit=z, f_star=z,
                   projection=proj, vis=vis)  # fmt: skip


def test_the_term_reads_the_simulated_spheres_normals_back(sphere):
    views = ViewSet.from_modality(sphere.thermal, torch.device("cpu"))
    m = TSCMethod()
    m.prepare(sphere.thermal, views, preset("fast").replace(lambda_dolp=1.0, dolp_gain="fixed"))
    right = float(m._dolp_term(_surface_of(sphere, views)))
    tilted = float(m._dolp_term(_surface_of(sphere, views, tilt_deg=5.0)))
    # the room is taken out: the emitted DoLP is Eq. 17 of the true zenith
    assert right < 1e-6
    assert tilted > 30 * right
    m.prepare(sphere.thermal, views, preset("fast").replace(lambda_dolp=1.0))
    m._dolp_term(_surface_of(sphere, views))
    assert m.dolp_gain == pytest.approx(1.0, abs=0.03)


def test_without_stokes_the_term_is_skipped_and_says_so(sphere):
    aolp_only = dataclasses.replace(sphere.thermal, stokes=None)
    views = ViewSet.from_modality(aolp_only, torch.device("cpu"))
    m = TSCMethod()
    m.prepare(
        aolp_only,
        views,
        preset("fast").replace(phase="emission", tsc_weighting="none", lambda_dolp=1.0),
    )
    assert m.dolp is None
    assert "lambda_dolp skipped" in m.report["dolp_warning"]


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("lambda_dolp", -1.0),
        ("dolp_eta", 1.0),
        ("dolp_gain", "auto"),
        ("dolp_max_zenith_deg", 0),
        ("dolp_views", "near"),
    ],
)
def test_bad_zenith_options_are_refused_by_name(key, value, sphere):
    views = ViewSet.from_modality(sphere.thermal, torch.device("cpu"))
    cfg = preset("fast").replace(lambda_dolp=1.0).replace(**{key: value})
    with pytest.raises(InputError, match=key):
        TSCMethod().prepare(sphere.thermal, views, cfg)


def _traced(views, stride: int = 7):
    """Pixels of views 0 and 1 on the simulated sphere, their rays' first hits on the
    analytic sphere and the true normals there (normalised units)."""
    mesh = load_object("sphere")
    centre = torch.tensor((mesh.bounds.mean(0) - views.offset) / views.scale, dtype=views.K.dtype)
    radius = 0.5 * float(mesh.extents[0]) / views.scale
    hw = views.height * views.width
    flat = torch.nonzero(views.masks.reshape(views.n_views, -1)[:2].reshape(-1)).squeeze(1)
    flat = flat[::stride]
    vid, flat = flat // hw, flat % hw
    uv = torch.stack([flat % views.width, flat // views.width], 1).to(views.K.dtype)
    o, d = views.rays(vid, uv)
    oc = o - centre
    b = (oc * d).sum(1)
    t = -b - torch.sqrt(b * b - (oc * oc).sum(1) + radius**2)  # first hit on the sphere
    x = o + t[:, None] * d
    n = torch.nn.functional.normalize(x - centre, dim=1)
    batch = PixelBatch(view_ids=vid, uv=uv, flat=flat, origins=o, dirs=d,
                       mask=torch.ones_like(vid, dtype=torch.bool))  # fmt: skip
    return batch, x, n, t


def _surface(x, normals, t, proj, vis):
    sel = torch.arange(len(x))
    return Surface(sel=sel, points=x, gradients=normals, normals=normals, features=x,
                   hit=vis[:, 0], f_star=t, projection=proj, vis=vis)  # fmt: skip


def test_the_source_view_reads_the_pixel_the_point_came_from(sphere):
    """``dolp_views="source"`` is the ``all`` term with each point seen by its own view
    only: the point lies on its pixel's ray, so it projects onto that pixel's centre."""
    views = ViewSet.from_modality(sphere.thermal, torch.device("cpu"))
    m = TSCMethod()
    m.prepare(sphere.thermal, views, preset("fast").replace(lambda_dolp=1.0, dolp_gain="fixed"))
    batch, x, n, t = _traced(views)
    tilt = torch.nn.functional.normalize(n + torch.tensor([0.0, 0.0, 0.1], dtype=n.dtype), dim=1)
    proj = project_to_views(x, views)
    own = torch.zeros(len(x), views.n_views, dtype=torch.bool)
    own[torch.arange(len(x)), batch.view_ids] = True
    got = []
    for normals in (n, tilt):
        surf = _surface(x, normals, t, proj, own)
        m.dolp_views = "source"
        source = float(m._dolp_term(surf, batch))
        m.dolp_views = "all"  # float32 projections land within 1e-4 px of the centres
        assert source == pytest.approx(float(m._dolp_term(surf, batch)), rel=1e-2)
        got.append(source)
    assert got[0] < 1e-7 and got[1] > 100 * got[0]  # noise-free: the true normals fit


@pytest.mark.parametrize("phase", ["pixel", "latent"])
def test_the_term_joins_the_loss_whatever_the_phase_rule(phase, sphere):
    views = ViewSet.from_modality(sphere.thermal, torch.device("cpu"))
    m = TSCMethod()
    cfg = preset("fast").replace(lambda_dolp=2.0, phase=phase, phase_latent_start=0.0)
    m.prepare(sphere.thermal, views, cfg)
    m.set_progress(0.5)
    batch, x, n, t = _traced(views)
    tilt = torch.nn.functional.normalize(n + torch.tensor([0.0, 0.0, 0.1], dtype=n.dtype), dim=1)
    proj = project_to_views(x, views)
    surf = _surface(x, tilt, t, proj, proj.in_view)
    out = m.loss(batch, surf)
    assert float(out["dolp"]) == pytest.approx(2.0 * float(m._dolp_term(surf, batch)))
    assert float(out["dolp"]) > 0


def test_the_baselines_skip_the_term_and_say_so(sphere):
    from tpmvs.baselines.mvas import MVASMethod

    views = ViewSet.from_modality(sphere.thermal, torch.device("cpu"))
    m = MVASMethod()
    m.prepare(sphere.thermal, views, preset("fast").replace(lambda_dolp=1.0))
    assert m.dolp is None
    assert "method 'tpmvs'" in m.report["dolp_warning"]
