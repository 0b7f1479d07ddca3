"""Normal-map colours and shading shared by the run outputs, the report and the figure."""

import numpy as np

from tpmvs.geometry import look_at
from tpmvs.polarimetry import normals_to_rgb, shade_normals


def test_normal_colours_in_the_camera_frame():
    R, _ = look_at(eye=(0.0, -1.0, 0.0), target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0))
    # World normals: towards the camera (-y), world up (+z = up on screen), world +x (right).
    n = np.array([[[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [np.nan] * 3]])
    rgb = normals_to_rgb(n, R).astype(int)
    np.testing.assert_array_equal(rgb[0, 0], [127, 127, 255])  # facing the viewer: blue
    np.testing.assert_array_equal(rgb[0, 1], [127, 255, 127])  # up on screen: green
    np.testing.assert_array_equal(rgb[0, 2], [255, 127, 127])  # right on screen: red
    np.testing.assert_array_equal(rgb[0, 3], [255, 255, 255])  # off the surface: white


def test_shading_is_lambert():
    R = np.eye(3)
    light = np.array([0.0, 0.0, -1.0])
    n = np.array([[[0.0, 0.0, -1.0], [0.0, -np.sqrt(0.5), -np.sqrt(0.5)], [0.0, 0.0, 1.0]]])
    g = shade_normals(n, R, light)[0, :, 0]
    np.testing.assert_allclose(g, [1.0, 0.15 + 0.85 * np.sqrt(0.5), 0.15])
