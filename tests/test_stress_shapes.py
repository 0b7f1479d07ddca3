"""Stress shapes (tpmvs.simulate.stress) and camera rings (SimConfig.elevations_deg)."""

from __future__ import annotations

import numpy as np
import pytest

from tpmvs.errors import InputError
from tpmvs.simulate import SimConfig, load_object, thermal_cameras
from tpmvs.simulate.objects import BUILTINS, STRESS_SHAPES
from tpmvs.simulate.stress import PX_PER_DIAG


def test_px_per_diag_matches_the_simulated_camera():
    # one pixel at the camera distance of the default capture, from the camera itself
    mesh = load_object("cup")
    cams = thermal_cameras(mesh, SimConfig(n_views=1))
    centre = 0.5 * (mesh.bounds[0] + mesh.bounds[1])
    dist = np.linalg.norm(cams[0].center - centre)
    diag = np.linalg.norm(mesh.bounds[1] - mesh.bounds[0])
    assert diag / (dist / cams[0].K[0, 0]) == pytest.approx(PX_PER_DIAG, rel=1e-6)


@pytest.mark.parametrize("name", ["spindle", "cup", "grooved"])
def test_stress_shapes_are_watertight_single_bodies_on_the_table(name):
    assert name in BUILTINS and name in STRESS_SHAPES
    mesh = load_object(name)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert len(mesh.split(only_watertight=False)) == 1
    assert mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-12)


def test_spindle_rods_are_one_to_three_pixels_wide():
    mesh = load_object("spindle")
    diag = np.linalg.norm(mesh.bounds[1] - mesh.bounds[0])
    v = mesh.vertices
    height = mesh.bounds[1, 2]
    px = diag / PX_PER_DIAG
    for z_lo, z_hi, width in ((0.15, 0.40, 3.0), (0.46, 0.68, 2.0), (0.74, 0.98, 1.0)):
        sel = (v[:, 2] > z_lo * height) & (v[:, 2] < z_hi * height)
        r = np.hypot(v[sel, 0], v[sel, 1])
        assert 2 * r.max() / px == pytest.approx(width, rel=0.02)


def test_fins_are_one_to_three_pixels_thick():
    mesh = load_object("finned")
    diag = np.linalg.norm(mesh.bounds[1] - mesh.bounds[0])
    px = diag / PX_PER_DIAG
    v = mesh.vertices
    z = 0.5 * mesh.bounds[1, 2]
    ring = v[np.abs(v[:, 2] - z) < 0.02 * mesh.bounds[1, 2]]
    r, th = np.hypot(ring[:, 0], ring[:, 1]), np.arctan2(ring[:, 1], ring[:, 0])
    r_out = r.max()
    r_mid = r.min() + 0.5 * (r_out - r.min())
    widths = []
    for c in np.arange(12) * 2 * np.pi / 12:
        d = np.abs((th - c + np.pi) % (2 * np.pi) - np.pi)
        near = d < 0.2
        inside = near & (r > r_mid)
        widths.append(2 * d[inside].max() * r_mid / px if inside.any() else 0.0)
    # four fins each at 1, 2, 3 px (within the angular sampling of the mesh)
    assert np.allclose(widths, np.repeat([1.0, 2.0, 3.0], 4), atol=0.35)


def test_elevation_rings_split_the_views_and_stagger_them():
    mesh = load_object("sphere")
    cams = thermal_cameras(mesh, SimConfig(n_views=24, elevations_deg=(20.0, -10.0)))
    centre = 0.5 * (mesh.bounds[0] + mesh.bounds[1])
    d = np.stack([c.center - centre for c in cams])
    el = np.degrees(np.arcsin(d[:, 2] / np.linalg.norm(d, axis=1)))
    assert np.allclose(el[:12], 20.0) and np.allclose(el[12:], -10.0)
    az = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
    gaps = (az[12:, None] - az[None, :12] + 180) % 360 - 180
    assert np.allclose(np.abs(gaps).min(1), 15.0)  # half of the 30° step
    single = thermal_cameras(mesh, SimConfig(n_views=12))
    assert np.allclose(single[3].R, cams[3].R)  # the first ring is the default ring
    with pytest.raises(InputError, match="elevations_deg"):
        SimConfig(n_views=4, elevations_deg=(20.0, 95.0))


def test_cli_elevations_option():
    import argparse

    from tpmvs.cli.simulate import config_from_args, register

    ap = argparse.ArgumentParser()
    register(ap.add_subparsers())
    args = ap.parse_args(
        ["simulate", "vase", "/tmp/x", "--views", "6", "--elevations", "20", "-10"]
    )
    assert config_from_args(args).elevations_deg == (20.0, -10.0)
