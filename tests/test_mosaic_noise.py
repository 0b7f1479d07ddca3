"""The noise estimate behind the reliability weights on a mosaic sensor's scene.

Oracle: the simulator's own noise σ (``tpmvs.simulate.thermal.noise_sigma``), which
the reconstruction never reads; a closed-form χ² for the robust estimator.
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
    config = SimConfig(n_views=2, sensor=sensor, thermal_mosaic=mosaic, seed=1)
    simulate_scene(load_object("sphere", size_m=0.1), tmp_path / "s", config, progress=False)
    m = load_scene(tmp_path / "s").thermal
    truth = noise_sigma(config)
    assert image_noise(m) == pytest.approx(truth, rel=0.1)
    if mosaic:  # on the object the four sub-pixels' different points read as noise
        on_object = rel.estimate_image_noise(m.images, m.angles_rad, m.masks)
        assert on_object > 1.5 * truth
