"""Emission against reflection in the reconstruction (tpmvs.recon.phase).

Oracles: the azimuth of the ground-truth normal (gt thermal normals of analytic
spheres rendered by the simulator; the tests may read the ground truth, the code
does not), a second rendering without the hot source (which pixels reflect it),
and the existing TSC losses (tsc_loss, MVAS's ambiguous one) as references.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from tpmvs.baselines.mvas import ambiguous_tsc_loss
from tpmvs.errors import InputError
from tpmvs.recon import phase as ph
from tpmvs.recon.config import preset
from tpmvs.recon.losses import projected_tangents, tsc_loss
from tpmvs.simulate import HotSource, Sensor, SimConfig, load_object, simulate_scene

ENV = 296.15
BASE = SimConfig(n_views=4, sensor=Sensor(64, 48, 12.0 * 320 / 64), t_env_K=ENV, netd_K=0.0)
SIZE = 0.15  # load_object's default bounding-box diagonal, metres


def render(**changes):
    return simulate_scene(load_object("sphere"), None, dataclasses.replace(BASE, **changes))


def gt_azimuth(scene) -> np.ndarray:
    m = scene.thermal
    n_cam = np.einsum("vij,vhwj->vhwi", m.R, scene.gt.thermal_normals)
    return np.arctan2(n_cam[..., 1], n_cam[..., 0])


def axis_error_deg(a, b) -> np.ndarray:
    """Angle between two axes (mod π), degrees."""
    return np.degrees(np.abs((np.asarray(a) - b + np.pi / 2) % np.pi - np.pi / 2))


def polarized(scene, rel: float = 1e-4) -> np.ndarray:
    """Object pixels whose (noise-free) linear polarization is not negligible."""
    st = scene.thermal.stokes
    return scene.thermal.masks & (np.hypot(st[..., 1], st[..., 2]) > rel * st[..., 0])


@pytest.fixture(scope="module")
def cold():
    return render(t_object_K=283.15)


@pytest.fixture(scope="module")
def warm():
    return render(t_object_K=318.15)


@pytest.fixture(scope="module")
def lit():
    """A warm sphere with a 450 K source on its +x side (fixed in the world), and the
    same sphere without it."""
    src = HotSource((0.8 * SIZE, 0.0, 0.2 * SIZE), 0.5 * SIZE, 450.0, drawn=False)
    return render(t_object_K=318.15, hot_sources=(src,)), render(t_object_K=318.15)


@pytest.mark.parametrize("name", ["cold", "warm"])
@pytest.mark.parametrize("mode", ["scene", "pixel"])
def test_phase_rule_gives_the_normal_azimuth_on_uniform_spheres(name, mode, request):
    scene = request.getfixturevalue(name)
    m = scene.thermal
    ok = polarized(scene)
    assert ok.sum() > 500
    signs = ph.phase_signs(m.stokes, m.masks, mode)
    err = axis_error_deg(ph.flip_aolp(m.aolp, signs), gt_azimuth(scene))[ok]
    assert np.percentile(err, 99) < 0.5
    # the paper's rule (AoLP = φ) is right on the warm sphere and 90° off on the cold one
    plain = np.median(axis_error_deg(m.aolp, gt_azimuth(scene))[ok])
    assert plain == pytest.approx(90.0 if name == "cold" else 0.0, abs=0.5)


def test_hot_source_flips_the_phase_and_the_latent_choice_recovers_it(lit):
    scene, plain = lit
    m = scene.thermal
    phi = gt_azimuth(scene)
    # oracle of where the sphere reflects the source: s0 differs from the render without it
    hot = m.masks & (np.abs(m.stokes[..., 0] - plain.thermal.stokes[..., 0]) > 1e-3)
    ok = polarized(scene)
    n_cam = np.einsum("vij,vhwj->vhwi", m.R, scene.gt.thermal_normals)
    strong = ok & (np.hypot(n_cam[..., 0], n_cam[..., 1]) > 0.5)  # projected normal length
    assert (hot & strong).sum() > 50 and (~hot & strong).sum() > 300
    # the source (450 K) outshines the object (318 K): AoLP = φ + π/2 where it is reflected
    err_obs = axis_error_deg(m.aolp, phi)
    assert np.median(err_obs[hot & strong]) == pytest.approx(90.0, abs=0.5)
    assert np.percentile(err_obs[~hot & ok], 99) < 0.5
    signs = ph.phase_signs(m.stokes, m.masks, "pixel")
    prior = ph.flip_aolp(m.aolp, signs)
    assert np.percentile(axis_error_deg(prior, phi)[~hot & ok], 99) < 0.5
    # s0 alone cannot see the flip (object brighter than the room there too) ...
    assert np.median(axis_error_deg(prior, phi)[hot & strong]) > 89.0
    # ... the latent choice does, from a current normal within 10° of the truth
    v, y, x = np.nonzero(strong)
    n = torch.as_tensor(scene.gt.thermal_normals[v, y, x], dtype=torch.float64)
    g = torch.Generator().manual_seed(0)
    axis = torch.nn.functional.normalize(torch.randn(n.shape, generator=g, dtype=n.dtype), dim=1)
    axis = torch.nn.functional.normalize(torch.cross(axis, n, dim=1), dim=1)
    tilt = math.radians(10.0)
    n_est = n * math.cos(tilt) + axis * math.sin(tilt)
    R = torch.as_tensor(m.R, dtype=torch.float64)
    parts = []
    for i in range(m.n_views):  # the observations of view i, one view each
        a = torch.as_tensor(prior[i][strong[i]], dtype=n.dtype)[:, None]
        parts.append(ph.latent_choice(n_est[v == i], a, R[i : i + 1])[:, 0])
    choice = torch.cat(parts)
    final = ph.flip_aolp(torch.as_tensor(prior[strong], dtype=n.dtype), torch.where(choice, -1, 1))
    err = axis_error_deg(final.numpy(), phi[strong])
    assert np.percentile(err, 99) < 0.5
    assert bool(choice[torch.as_tensor(hot[strong])].all())


def test_latent_loss_matches_the_references_at_its_limits():
    g = torch.Generator().manual_seed(1)
    n = torch.nn.functional.normalize(torch.randn(50, 3, generator=g, dtype=torch.float64), dim=1)
    aolp = torch.rand(50, 6, generator=g, dtype=torch.float64) * math.pi
    q, _ = torch.linalg.qr(torch.randn(6, 3, 3, generator=g, dtype=torch.float64))
    vis = torch.rand(50, 6, generator=g) > 0.3
    w = torch.rand(50, 6, generator=g, dtype=torch.float64)
    ref = tsc_loss(n, projected_tangents(aolp, q), vis, w)
    never, share = ph.latent_tsc_loss(n, aolp, q, vis, w, margin=math.inf)
    assert float(never) == pytest.approx(float(ref), rel=1e-12) and float(share) == 0.0
    amb = ambiguous_tsc_loss(n, aolp, q, vis, w)
    free, share = ph.latent_tsc_loss(n, aolp, q, vis, w, margin=0.0)
    assert float(free) == pytest.approx(float(amb), rel=1e-12) and 0 < float(share) < 1


def test_pixel_rule_leaves_a_warm_object_untouched(warm):
    """On a warm object in a uniform room ``pixel`` is ``emission`` bit for bit (the
    fast preset's results on warm objects do not change)."""
    m = dataclasses.replace(warm.thermal)
    noisy = render(t_object_K=318.15, netd_K=0.04).thermal
    for mod in (m, noisy):
        signs = ph.phase_signs(mod.stokes, mod.masks, "pixel")
        assert (signs == 1).all()
        assert np.array_equal(ph.flip_aolp(mod.aolp, signs), mod.aolp)


def test_flip_is_a_quarter_turn_and_its_own_inverse():
    a = np.linspace(0, np.pi, 7, endpoint=False)
    s = -np.ones_like(a)
    assert np.allclose(axis_error_deg(ph.flip_aolp(a, s), a), 90.0)
    assert np.allclose(axis_error_deg(ph.flip_aolp(ph.flip_aolp(a, s), s), a), 0.0, atol=1e-9)
    assert np.allclose(ph.flip_aolp(a, -s), a)


def test_phase_rule_refuses_a_bad_mode_and_a_scene_without_background(cold):
    m = cold.thermal
    with pytest.raises(InputError, match="phase"):
        ph.phase_signs(m.stokes, m.masks, "bogus")
    with pytest.raises(InputError, match="background"):
        ph.phase_signs(m.stokes, np.ones_like(m.masks), "pixel")
    assert (ph.phase_signs(m.stokes, m.masks, "emission") == 1).all()


def test_near_zero_contrast_warns_and_stays_finite():
    from tpmvs.recon import reliability as rel

    reports = {}
    for dt in (1.0, 22.0):
        scene = render(t_object_K=ENV + dt, netd_K=0.04)
        m = scene.thermal
        sigma_i = rel.estimate_image_noise(m.images, m.angles_rad, m.masks)
        s0n, s12n = rel.stokes_noise_std(sigma_i, m.angles_rad)
        w = rel.aolp_reliability(torch.as_tensor(m.stokes), s12n).numpy()
        reports[dt] = ph.phase_report(m.stokes, m.masks, w, s0n)
        json.dumps(reports[dt], allow_nan=False)  # finite, JSON-able
    assert reports[1.0]["warning"] and "temperature" in reports[1.0]["warning"]
    assert reports[22.0]["warning"] is None
    assert reports[1.0]["informative_share"] < reports[22.0]["informative_share"]
    assert reports[22.0]["cold_share"] == 0.0


def test_low_dolp_at_high_contrast_is_not_blamed_on_the_temperature():
    """The warning's cause follows the measured contrast: a warm object whose AoLP is
    unusable (here: a noise estimate 100x too high) is told about DoLP and noise."""
    from tpmvs.recon import reliability as rel

    m = render(t_object_K=ENV + 22.0, netd_K=0.04).thermal
    sigma_i = rel.estimate_image_noise(m.images, m.angles_rad, m.masks)
    s0n, s12n = rel.stokes_noise_std(sigma_i, m.angles_rad)
    w = rel.aolp_reliability(torch.as_tensor(m.stokes), 100 * s12n).numpy()
    rep = ph.phase_report(m.stokes, m.masks, w, s0n)
    assert rep["contrast_sigma"] > ph.HIGH_CONTRAST_SIGMA
    assert rep["informative_share"] < ph.MIN_INFORMATIVE_SHARE
    assert "polarization is too low" in rep["warning"]
    assert "temperature of its surroundings" not in rep["warning"]


def test_cold_object_with_emission_phase_is_told(cold):
    rep = ph.phase_report(cold.thermal.stokes, cold.thermal.masks, None, None)
    assert rep["cold_share"] > 0.99
    assert "phase=pixel" in ph.cold_warning(rep, "emission")
    assert ph.cold_warning(rep, "pixel") is None


def test_reconstruct_writes_the_report_and_no_nan(tmp_path):
    from tpmvs.recon.trainer import reconstruct

    scene = render(t_object_K=ENV + 1.0, netd_K=0.04)
    cfg = preset("fast").replace(
        phase="latent",
        phase_latent_start=0.0,
        epochs=1,
        steps_per_epoch=4,
        batch_pixels=256,
        eikonal_points=128,
        mesh_resolution=32,
        normal_maps=False,
        progress=False,
        device="cpu",
    )
    res = reconstruct(scene, tmp_path / "run", cfg)
    rep = json.loads((tmp_path / "run" / "config.json").read_text())["phase_report"]
    assert rep["phase"] == "latent" and rep["warning"]
    assert all(math.isfinite(v) for h in res.history for v in h.values())
    assert "phase_flip" in res.history[-1]


def test_presets_keep_the_paper_phase():
    assert preset("paper").phase == "emission"
    assert preset("fast").phase == "pixel"
    with pytest.raises(InputError, match="phase"):
        ph.check_mode("reflection")


@pytest.mark.parametrize(
    ("key", "value"), [("phase", "reflection"), ("phase_margin", -0.1), ("phase_latent_start", 2)]
)
def test_bad_phase_options_are_refused_by_name(key, value, warm):
    from tpmvs.recon.methods import TSCMethod
    from tpmvs.render.views import ViewSet

    views = ViewSet.from_modality(warm.thermal, torch.device("cpu"))
    with pytest.raises(InputError, match=key):
        TSCMethod().prepare(warm.thermal, views, preset("fast").replace(**{key: value}))
