"""The noise estimate and the IFOV factor behind the reliability weights on a mosaic
sensor's scene.

Oracles: the simulator's own noise σ (``tpmvs.simulate.thermal.noise_sigma``), which
the reconstruction never reads, and its closed-form share after centred
demosaicing; a closed-form χ² for the robust estimator; a naive per-pixel loop for
the IFOV factor; the ground-truth normals' azimuth for what the factor buys.
"""

import numpy as np
import pytest
from scipy.stats import chi2

from tpmvs.recon import reliability as rel
from tpmvs.recon.methods import image_noise
from tpmvs.simulate import Sensor, SimConfig, load_object, simulate_scene
from tpmvs.simulate.thermal import noise_sigma

ANGLES = np.deg2rad([0.0, 45.0, 90.0, 135.0])


def test_robust_noise_ignores_a_minority_of_misfit_pixels():
    rng = np.random.default_rng(3)
    images = rng.normal(1.0, 0.02, (20000, 4))
    images[:2000] += rng.normal(0.0, 0.5, (2000, 4))  # 10 % edge pixels: not noise
    clean = rel.estimate_image_noise(images[2000:], ANGLES)
    assert clean == pytest.approx(0.02, rel=0.03)
    assert rel.estimate_image_noise(images, ANGLES) > 3 * 0.02
    # the median of the mixture sits at the clean χ²(1) quantile 0.5 / 0.9 (outliers above it)
    expected = 0.02 * np.sqrt(chi2.ppf(0.5 / 0.9, 1) / chi2.ppf(0.5, 1))  # 1.10 σ
    assert rel.estimate_image_noise(images, ANGLES, robust=True) == pytest.approx(
        expected, rel=0.04
    )


@pytest.mark.parametrize("mosaic", [False, True])
def test_scene_noise_estimate_matches_the_simulated_noise(tmp_path, mosaic):
    from tpmvs.data import load_scene

    sensor = Sensor(width=128, height=104, pitch_um=30.0)
    config = SimConfig(
        n_views=2, sensor=sensor, thermal_mosaic=mosaic, seed=1, mosaic_demosaic="superpixel"
    )
    simulate_scene(load_object("sphere", size_m=0.1), tmp_path / "s", config, progress=False)
    m = load_scene(tmp_path / "s").thermal
    truth = noise_sigma(config)
    assert image_noise(m) == pytest.approx(truth, rel=0.1)
    if mosaic:  # on the object the four sub-pixels' different points read as noise
        on_object = rel.estimate_image_noise(m.images, m.angles_rad, m.masks)
        assert on_object > 1.5 * truth


def test_centred_demosaicing_lowers_the_noise_by_its_weights(tmp_path):
    """Centred demosaicing interpolates each angle with weights 9/16, 3/16, 3/16,
    1/16 of independent raw pixels: the noise std of each angle image becomes
    ``σ √(81 + 9 + 9 + 1) / 16 = 0.625 σ``, and the background estimate finds it."""
    from tpmvs.data import load_scene

    sensor = Sensor(width=128, height=104, pitch_um=30.0)
    config = SimConfig(
        n_views=2, sensor=sensor, thermal_mosaic=True, mosaic_demosaic="centred", seed=1
    )
    simulate_scene(load_object("sphere", size_m=0.1), tmp_path / "s", config, progress=False)
    m = load_scene(tmp_path / "s").thermal
    assert image_noise(m) == pytest.approx(0.625 * noise_sigma(config), rel=0.1)


def test_ifov_factor_against_a_naive_loop():
    import torch

    rng = np.random.default_rng(5)
    st = np.stack([rng.uniform(5, 6, (2, 7, 9)), *rng.normal(0, 0.05, (2, 2, 7, 9))], -1)
    st[0, 3, 4, 0] = 9.0  # a hot pixel: its neighbours' range jumps
    got = rel.ifov_factor(torch.as_tensor(st), 30.0).numpy()
    ref = np.empty(st.shape[:-1])
    for v in range(2):
        for i in range(7):
            for j in range(9):
                win = st[v, max(i - 1, 0) : i + 2, max(j - 1, 0) : j + 2, 0]
                q = (win.max() - win.min()) / np.hypot(*st[v, i, j, 1:])
                ref[v, i, j] = 1 / (1 + q / 30.0)
    np.testing.assert_allclose(got, ref, rtol=1e-12)
    assert got[0, 2:5, 3:6].max() < got[0, 0, 0]  # the hot pixel's 3x3 loses weight
    flat = np.zeros((1, 4, 4, 3))
    flat[..., 0], flat[..., 1] = 5.0, 0.01
    assert np.all(rel.ifov_factor(torch.as_tensor(flat), 30.0).numpy() == 1.0)
    with pytest.raises(Exception, match="scale: must be positive"):
        rel.ifov_factor(torch.as_tensor(flat), 0.0)


@pytest.mark.parametrize("mosaic", [False, True])
def test_ifov_factor_weights_only_mosaic_scenes_and_lowers_their_aolp_error(tmp_path, mosaic):
    """The factor multiplies a mosaic scene's weights and leaves a rotating
    polarizer's alone; on the mosaic scene the weighted AoLP error against the
    ground-truth azimuth falls with it (the pixels it weakens are the wrong ones)."""
    import torch

    from tpmvs.data import load_scene
    from tpmvs.polarimetry import aolp
    from tpmvs.recon.methods import reliability_maps
    from tpmvs.render.views import ViewSet

    sensor = Sensor(width=192, height=160, pitch_um=20.0)
    config = SimConfig(
        n_views=2, sensor=sensor, thermal_mosaic=mosaic, seed=2, mosaic_demosaic="centred"
    )
    scene = simulate_scene(load_object("vase", size_m=0.1), tmp_path / "s", config, progress=False)
    m = load_scene(tmp_path / "s").thermal
    views = ViewSet.from_modality(m, torch.device("cpu"))
    plain = reliability_maps(m, views, None).numpy()
    weighted = reliability_maps(m, views, None, mosaic_ifov=10.0).numpy()
    with pytest.raises(Exception, match="mosaic_ifov: must be 0 \\(off\\) or positive"):
        reliability_maps(m, views, None, mosaic_ifov=-1.0)
    if not mosaic:
        np.testing.assert_array_equal(weighted, plain)
        return
    factor = rel.ifov_factor(torch.as_tensor(m.stokes, dtype=views.K.dtype), 10.0).numpy()
    np.testing.assert_allclose(weighted, plain * factor, rtol=1e-6)
    ncam = np.stack([scene.gt.thermal_normals[i] @ m.cameras[i].R.T for i in range(2)])
    phi = np.arctan2(ncam[..., 1], ncam[..., 0]) % np.pi
    d = np.abs(np.asarray(aolp(m.stokes), np.float64) - phi) % np.pi
    err = np.minimum(d, np.pi - d)
    # where the azimuth is defined: zenith (from the optical axis) over 20°
    on = np.asarray(m.masks, bool) & np.isfinite(phi) & (np.abs(ncam[..., 2]) < np.cos(0.35))
    # 0.87 with the default scale on this small scene (a third of its pixels are edges)
    assert np.average(err[on], weights=weighted[on]) < 0.93 * np.average(err[on], weights=plain[on])


@pytest.mark.parametrize("method", ["superpixel", "centred"])
def test_thermography_noise_of_a_mosaic_scene_is_the_sensors(tmp_path, method):
    """The thermography's noise of s0 and s1/s2 on a mosaic scene: the sensor's σ
    through the Stokes fit (σ and √2 σ; centred: its s1/s2 at 0.625 of that), not
    the object's misfit, which holds the four samples' different points."""
    from tpmvs.data import load_scene
    from tpmvs.thermography.radiometry import scene_radiometry
    from tpmvs.thermography.run import image_noise as thermography_noise

    sensor = Sensor(width=128, height=104, pitch_um=30.0)
    config = SimConfig(
        n_views=2, sensor=sensor, thermal_mosaic=True, mosaic_demosaic=method, seed=1
    )
    simulate_scene(load_object("sphere", size_m=0.1), tmp_path / "s", config, progress=False)
    scene = load_scene(tmp_path / "s")
    m = scene.thermal
    rad = scene_radiometry(m)
    s0n, s12n, how = thermography_noise(scene, rad, np.asarray(m.stokes)[..., 0])
    truth = noise_sigma(config)
    share = 0.625 if method == "centred" else 1.0
    assert "background" in how
    assert s0n == pytest.approx(truth, rel=0.1)
    assert s12n == pytest.approx(np.sqrt(2) * share * truth, rel=0.1)
    on_object = rel.estimate_image_noise(m.images, m.angles_rad, m.masks)
    assert on_object > 1.5 * share * truth  # what it took before: not the sensor's noise
