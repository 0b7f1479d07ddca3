"""Mesh extraction keeps the parts that are cut off from the body (component_share)."""

from __future__ import annotations

import numpy as np
import torch

from tpmvs.fields.analytic import AnalyticSphere
from tpmvs.recon.config import preset
from tpmvs.recon.mesh import extract_mesh


class TwoSpheres(torch.nn.Module):
    """A body (r = 0.5) and a detached small part (r = 0.1): the union's exact SDF."""

    def __init__(self) -> None:
        super().__init__()
        self.a = AnalyticSphere(0.5, (-0.3, 0.0, 0.0))
        self.b = AnalyticSphere(0.1, (0.6, 0.0, 0.0))

    def sdf_and_feature(self, x):
        fa, feat = self.a.sdf_and_feature(x)
        return torch.minimum(fa, self.b.sdf_and_feature(x)[0]), feat

    def sdf(self, x):
        return self.sdf_and_feature(x)[0]


def test_component_share_keeps_the_small_part_and_one_keeps_only_the_body():
    field, scale = TwoSpheres(), np.eye(4)
    only = extract_mesh(field, scale, 64)
    both = extract_mesh(field, scale, 64, component_share=0.01)
    assert len(only.split(only_watertight=False)) == 1
    assert only.bounds[1, 0] < 0.25  # the body alone
    parts = both.split(only_watertight=False)
    assert len(parts) == 2
    # the areas match the two spheres' (4 pi r^2) to the resolution of the grid
    areas = sorted(p.area for p in parts)
    np.testing.assert_allclose(areas, [4 * np.pi * 0.1**2, 4 * np.pi * 0.5**2], rtol=0.05)
    ratio = len(parts[1].faces) / len(parts[0].faces)
    small_share = min(ratio, 1 / ratio)
    kept = extract_mesh(field, scale, 64, component_share=1.5 * small_share)
    assert len(kept.split(only_watertight=False)) == 1  # below the share: dropped
    assert preset("fast").component_share <= 1.0


def _masks(mesh, cameras):
    """Ray-cast masks of ``mesh`` (the oracle's silhouettes)."""
    from tpmvs.geometry import pixel_grid, pixel_rays

    out = []
    for cam in cameras:
        uv = pixel_grid(cam.width, cam.height).reshape(-1, 2)
        o, d = pixel_rays(uv, cam.K, cam.R, cam.t)
        out.append(mesh.ray.intersects_any(o, d).reshape(cam.height, cam.width))
    return np.stack(out)


def test_the_silhouettes_keep_a_cut_off_part_and_drop_an_enclosed_shell_and_a_floater():
    import trimesh

    from tpmvs.geometry import turntable_cameras
    from tpmvs.recon.mesh import needed_components

    body = trimesh.creation.icosphere(4, radius=0.5)
    rod = trimesh.creation.box((0.06, 0.06, 0.5))
    rod.apply_translation((0.0, 0.0, 0.8))  # above the body, cut from it
    shell = trimesh.creation.icosphere(2, radius=0.1)  # inside the body
    floater = trimesh.creation.icosphere(2, radius=0.05)
    floater.apply_translation((0.0, 0.0, 1.4))  # not in the masks
    W, H = 160, 128
    K = np.array([[160.0, 0, (W - 1) / 2], [0, 160.0, (H - 1) / 2], [0, 0, 1]])
    cams = turntable_cameras(24, 4.0, 20.0, K, W, H, target=(0, 0, 0.4))
    masks = _masks(trimesh.util.concatenate([body, rod]), cams)
    # a plate beside the rod's top: views along x see it in front of the rod (inside
    # the masks, covering them alone), views along y see it outside them
    plate = trimesh.creation.box((0.05, 0.3, 0.2))
    plate.apply_translation((0.0, 0.3, 0.9))
    need = needed_components([body, rod, shell, floater, plate], cams, masks)
    assert need == [True, True, False, False, False]
    # without the in-mask share it would be kept
    loose = needed_components([body, rod, shell, floater, plate], cams, masks, min_inside=0)
    assert loose == [True, True, False, False, True]
    # the same rod seen only in one view is not enough (min_views=2)
    one = np.zeros_like(masks)
    one[0] = masks[0]
    assert needed_components([body, rod], cams, one) == [True, False]


def test_extract_mesh_with_silhouettes_keeps_the_part_the_masks_show():
    from tpmvs.geometry import turntable_cameras

    field, scale = TwoSpheres(), np.eye(4)
    W, H = 80, 64
    K = np.array([[60.0, 0, (W - 1) / 2], [0, 60.0, (H - 1) / 2], [0, 0, 1]])
    cams = turntable_cameras(8, 4.0, 20.0, K, W, H)
    both = extract_mesh(field, scale, 64, component_share=0.01)
    masks = _masks(both, cams)
    kept = extract_mesh(field, scale, 64, silhouettes=(cams, masks))
    assert len(kept.split(only_watertight=False)) == 2
    body_only = _masks(extract_mesh(field, scale, 64), cams)  # masks without the part
    dropped = extract_mesh(field, scale, 64, silhouettes=(cams, body_only))
    assert len(dropped.split(only_watertight=False)) == 1
