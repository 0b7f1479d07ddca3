"""Mesh extraction clipped to a second signed distance: the silhouettes' visual hull
(``TrainConfig.mesh_hull_px``, issue 12). Oracles: concentric and offset spheres
(the intersection of two balls is the smaller one in closed form), and the masks of
an analytic sphere."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from tpmvs.errors import InputError
from tpmvs.fields.analytic import AnalyticSphere
from tpmvs.recon.config import preset
from tpmvs.recon.hull import hull_sdf
from tpmvs.recon.mesh import extract_mesh, sdf_grid
from tpmvs.recon.synthetic import sphere_scene
from tpmvs.recon.trainer import reconstruct
from tpmvs.render.views import ViewSet

RES = 64
CELL = 2.0 / (RES - 1)


def ball(radius: float, centre=(0.0, 0.0, 0.0)):
    """The exact SDF of a ball as a clip function."""
    c = torch.tensor(centre, dtype=torch.float32)
    return lambda x: (x.to(torch.float32) - c).norm(dim=-1) - radius


def radii(mesh, centre=(0.0, 0.0, 0.0)) -> np.ndarray:
    return np.linalg.norm(mesh.vertices - np.asarray(centre), axis=1)


def test_a_clip_that_contains_the_solid_changes_nothing():
    field = AnalyticSphere(0.5)
    plain = sdf_grid(field, RES)
    clipped = sdf_grid(field, RES, clip=ball(0.8))
    np.testing.assert_array_equal(clipped, plain)  # bit for bit: positive f is kept


def test_the_clipped_solid_is_the_intersection():
    # a ball of 0.5 clipped by a ball of 0.3 around the same centre is the smaller ball
    mesh = extract_mesh(AnalyticSphere(0.5), np.eye(4), RES, clip=ball(0.3))
    r = radii(mesh)
    assert np.abs(r - 0.3).max() < 0.5 * CELL
    # without the clip, the larger one
    assert np.abs(radii(extract_mesh(AnalyticSphere(0.5), np.eye(4), RES)) - 0.5).max() < 0.5 * CELL


def test_deep_inside_blocks_that_are_skipped_for_the_field_are_clipped_too():
    # a ball of 0.95: most 8^3 blocks lie deep inside it and are filled, not evaluated;
    # a small clip ball away from the centre must still cut them away
    centre = (0.4, -0.1, 0.2)
    grid = sdf_grid(AnalyticSphere(0.95), RES, block=8, clip=ball(0.2, centre))
    axis = np.linspace(-1, 1, RES)
    x, y, z = np.meshgrid(axis, axis, axis, indexing="ij")
    inside = grid < 0
    dist = np.sqrt((x - centre[0]) ** 2 + (y - centre[1]) ** 2 + (z - centre[2]) ** 2)
    # the negative grid points are those of the small ball (both balls' SDFs exact)
    np.testing.assert_array_equal(inside, (dist < 0.2) & (np.sqrt(x**2 + y**2 + z**2) < 0.95))
    mesh = extract_mesh(AnalyticSphere(0.95), np.eye(4), RES, clip=ball(0.2, centre))
    assert np.abs(radii(mesh, centre) - 0.2).max() < 0.5 * CELL


class SphereWithBlob(torch.nn.Module):
    """A sphere of 0.5 and a blob (r = 0.15) stuck to it at +x: the union's SDF."""

    def __init__(self) -> None:
        super().__init__()
        self.a = AnalyticSphere(0.5)
        self.b = AnalyticSphere(0.15, (0.58, 0.0, 0.0))

    def sdf(self, x):
        return torch.minimum(self.a.sdf(x), self.b.sdf(x))


def test_the_visual_hull_cuts_a_blob_that_no_mask_shows_and_keeps_the_sphere():
    # the masks are of the sphere alone (its normalised radius 0.5); the field also
    # has a blob outside every silhouette, as a sheet beside a thin part would be
    scene = sphere_scene(n_views=12, width=96, height=80, normalized_radius=0.5, fill=0.6)
    views = ViewSet.from_modality(scene.thermal, dtype=torch.float64)
    px = float(views.centers[0].norm() / views.K[0, 0, 0])  # one pixel at the centre
    field = SphereWithBlob()

    def clip(x):
        return hull_sdf(x.to(views.K), views, 1.0)

    eye = np.eye(4)
    plain = extract_mesh(field, eye, RES)
    cut = extract_mesh(field, eye, RES, clip=clip)
    assert radii(plain).max() > 0.7  # the blob reaches 0.73
    # clipped: every vertex within the grown silhouettes of the sphere (1 px margin, the
    # pixel grid's 1.5 px, a cell), and the sphere itself intact (no vertex inside it)
    assert radii(cut).max() < 0.5 + 2.5 * px + CELL
    assert radii(cut).min() > 0.5 - 0.5 * CELL
    far = cut.vertices[:, 0] < 0.2  # away from the blob: the sphere as it was
    assert np.abs(radii(cut)[far] - 0.5).max() < 0.5 * CELL


def test_the_trainer_clips_its_mesh_when_asked(tmp_path):
    scene = sphere_scene(n_views=8, width=64, height=48)
    cfg = preset("small").replace(epochs=1, steps_per_epoch=2, normal_maps=False, progress=False)
    cfg = cfg.replace(mesh_resolution=48)
    plain = reconstruct(scene, tmp_path / "plain", cfg)
    # the same trained field, meshed again with the clip (a finished run, resumed: the
    # documented re-mesh), so that the two meshes differ only by the clip; two trainings
    # with one seed need not agree to the last bit across machines and thread counts
    shutil.copytree(tmp_path / "plain", tmp_path / "tight")
    tight = reconstruct(scene, tmp_path / "tight", cfg.replace(mesh_hull_px=0.0), resume=True)
    assert tight.steps == plain.steps
    import trimesh

    a, b = trimesh.load(plain.mesh_path), trimesh.load(tight.mesh_path)
    # raising the field's negative values only moves each zero crossing along its grid
    # edge towards the inside end, so the clipped mesh lies within the plain one's bounds
    # (up to round-off: a millionth of the diagonal); and within the masks' hull: a point
    # of it projects into every mask
    tol = 1e-6 * float(np.linalg.norm(a.bounds[1] - a.bounds[0]))
    assert np.all(b.bounds[0] >= a.bounds[0] - tol) and np.all(b.bounds[1] <= a.bounds[1] + tol)
    views = ViewSet.from_modality(scene.thermal, dtype=torch.float64)
    s, c = scene.thermal.scale_mat[0, 0], scene.thermal.scale_mat[:3, 3]
    pts = torch.as_tensor((b.vertices - c) / s)
    px = float(views.centers[0].norm() / views.K[0, 0, 0])
    assert float(hull_sdf(pts, views, 0.0).max()) < 2.5 * px


@pytest.mark.parametrize("bad", [-1.0, "wide", True, float("nan"), float("inf")])
def test_a_bad_hull_margin_is_named(tmp_path, bad):
    scene = sphere_scene(n_views=4, width=32, height=24)
    cfg = preset("small").replace(epochs=1, steps_per_epoch=1, mesh_hull_px=bad)
    with pytest.raises(InputError, match="mesh_hull_px"):
        reconstruct(scene, tmp_path, cfg)


def _thin_part_frame(object_s0: float, room_s0: float):
    """A disc (in the mask), a one-pixel rod attached to it at 0.3 of the contrast (a
    part the cut missed), and a blob at 0.8 that does not touch the disc (clutter)."""
    s0 = np.full((40, 40), room_s0)
    v, u = np.mgrid[0:40, 0:40]
    disc = (u - 12) ** 2 + (v - 20) ** 2 <= 36
    rod = (v == 20) & (u > 12) & (u <= 26)
    blob = (u - 33) ** 2 + (v - 8) ** 2 <= 4
    s0[rod & ~disc] = room_s0 + 0.3 * (object_s0 - room_s0)
    s0[blob] = room_s0 + 0.8 * (object_s0 - room_s0)
    s0[disc] = object_s0
    return s0, disc, rod


@pytest.mark.parametrize("object_s0, room_s0", [(2.0, 1.0), (0.2, 1.0)])  # hotter, colder
def test_grown_masks_take_a_thin_part_the_cut_missed_and_leave_clutter_out(object_s0, room_s0):
    from tpmvs.recon.hull import grown_masks

    s0, disc, rod = _thin_part_frame(object_s0, room_s0)
    masks = np.stack([disc, np.zeros_like(disc)])  # the second view: an empty mask
    got = grown_masks(masks, np.stack([s0, s0]), level=0.1)
    np.testing.assert_array_equal(got[0], disc | rod)  # the rod joins, the blob does not
    np.testing.assert_array_equal(got[1], masks[1])
    # above the rod's contrast nothing joins
    np.testing.assert_array_equal(grown_masks(masks, np.stack([s0, s0]), level=0.4), masks)


def test_the_clip_keeps_a_part_that_one_mask_lost():
    """The sphere's masks with a cap of one view cut away (a part lost under that
    view's cut), while its s0 still shows the cap: the hull of the plain masks cuts the
    sphere there, the hull of the grown masks does not."""
    from tpmvs.recon.hull import grown_masks, signed_distance_maps

    scene = sphere_scene(n_views=8, width=64, height=48, normalized_radius=0.5, fill=0.6)
    views = ViewSet.from_modality(scene.thermal, dtype=torch.float64)
    masks = views.masks.cpu().numpy().copy()
    s0 = np.where(masks, 2.0, 1.0)
    rows = np.nonzero(masks[0].any(1))[0]
    lost = masks[0] & (np.arange(masks.shape[1])[:, None] < rows.min() + 4)  # 4 top rows
    masks[0] &= ~lost
    s0[0][lost] = 1.5  # half covered: under the mask's cut, over the growth's 0.3
    d = np.random.default_rng(0).normal(size=(4000, 3))
    pts = torch.as_tensor(0.5 * d / np.linalg.norm(d, axis=1, keepdims=True))  # on the sphere
    plain = hull_sdf(pts, views, 1.0, signed_distance_maps(views, masks))
    grown = hull_sdf(pts, views, 1.0, signed_distance_maps(views, grown_masks(masks, s0)))
    px = float(views.centers[0].norm() / views.K[0, 0, 0])
    assert float(plain.max()) > 2 * px  # the plain hull cuts the cap off the sphere
    assert float(grown.max()) <= 0.0  # every surface point inside the grown hull


def test_the_hull_level_default_is_the_mask_cut():
    """The clip grows its masks at the level `tpmvs ingest` cuts masks at (0.3)."""
    from tpmvs.polarimetry.mask import DEFAULT_LEVEL
    from tpmvs.recon.config import TrainConfig
    from tpmvs.recon.hull import GROW_LEVEL

    assert TrainConfig().mesh_hull_level == GROW_LEVEL == DEFAULT_LEVEL == 0.3
    assert preset("fast").mesh_hull_level == GROW_LEVEL


@pytest.mark.parametrize("bad", [0.0, 1.5, "dim", True, float("nan")])
def test_a_bad_hull_level_is_named(tmp_path, bad):
    scene = sphere_scene(n_views=4, width=32, height=24)
    cfg = preset("small").replace(epochs=1, steps_per_epoch=1, mesh_hull_level=bad)
    with pytest.raises(InputError, match="mesh_hull_level"):
        reconstruct(scene, tmp_path, cfg)
