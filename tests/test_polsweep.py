"""The polarimetric sweep (tpmvs.recon.polsweep) on closed-form scenes.

Oracles: the emission model of ``tpmvs.physics.emission`` written out by hand
(s0 and s1 from ε̄, B and B_env), and an ellipsoid whose every pixel's point,
normal, AoLP and DoLP are known in closed form (a sphere would not do: its AoLP
fits every depth; the DoLP is what makes depth observable).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from test_recon_trainer import tiny
from tpmvs.data.types import Modality, Scene
from tpmvs.errors import InputError
from tpmvs.geometry import normal_azimuth, pixel_grid, pixel_rays, turntable_cameras
from tpmvs.physics.emission import emission_dolp as model_dolp
from tpmvs.recon import polsweep as ps
from tpmvs.recon.trainer import reconstruct
from tpmvs.render.views import ViewSet

ETA, B_OBJ, B_ENV, EPS = 1.5, 70.0, 50.0, 0.9
AXES = np.array([0.05, 0.035, 0.028])  # ellipsoid semi-axes (m)


def ellipsoid_scene(
    n_views=24, width=96, height=72, b_obj=B_OBJ, axes=AXES, ball=None, elevations=(20.0,)
):
    """Ellipsoid at the origin, turntable at 20°, Stokes from the emission model.

    ``ball``: ``(centre, radius)`` of a sphere beside it (it hides part of the
    ellipsoid from some views, as a concavity's wall does). ``elevations``: rings of
    views that share ``n_views``, each ring's views between the previous ring's (as
    ``tpmvs simulate --elevations``)."""
    r = axes.max()
    f = 0.7 * height / 2 / np.tan(np.arcsin(r / 0.4))
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    cams, start = [], 0.0
    for el in elevations:
        n = n_views // len(elevations)
        cams += turntable_cameras(n, 0.4, el, K, width, height, start_deg=start)
        start += 180.0 / n
    uv = pixel_grid(width, height)
    masks, stokes, aolp, depth, normals = [], [], [], [], []
    for cam in cams:
        o, d = pixel_rays(uv, cam.K, cam.R, cam.t)
        oa, da = o / axes, d / axes
        a, b, c = (da * da).sum(-1), (oa * da).sum(-1), (oa * oa).sum(-1) - 1
        disc = b * b - a * c
        hit = disc > 0
        t = (-b - np.sqrt(np.clip(disc, 0, None))) / a
        x = o + t[..., None] * d
        n = x / axes**2
        if ball is not None:
            c, rb = np.asarray(ball[0], float), float(ball[1])
            bb = ((o - c) * d).sum(-1)
            disc2 = bb * bb - ((o - c) ** 2).sum(-1) + rb * rb
            t2 = -bb - np.sqrt(np.clip(disc2, 0, None))
            near = (disc2 > 0) & (~hit | (t2 < t))
            t = np.where(near, t2, t)
            hit = hit | (disc2 > 0)
            x = o + t[..., None] * d
            n = np.where(near[..., None], x - c, n)
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        phi = np.where(hit, normal_azimuth(n @ cam.R.T), 0.0)
        theta = np.arccos(np.clip(-(n * d).sum(-1), 0, 1))
        rho = np.where(hit, model_dolp(np.where(hit, theta, 0.0), ETA), 0.0)
        s0 = np.where(hit, EPS * b_obj + (1 - EPS) * B_ENV, B_ENV)
        s12 = rho * EPS * (b_obj - B_ENV)  # negative for a cold object: AoLP turns by 90°
        s = np.stack([s0, s12 * np.cos(2 * phi), s12 * np.sin(2 * phi)], -1)
        masks.append(hit)
        stokes.append(s)
        aolp.append(phi)
        depth.append(np.where(hit, t, np.nan))
        normals.append(n)
    S = np.eye(4)
    S[:3, :3] *= r / 0.8
    modality = Modality(
        name="thermal",
        cameras=cams,
        scale_mat=S,
        masks=np.stack(masks),
        stokes=np.stack(stokes).astype(np.float32),
        aolp=np.stack(aolp).astype(np.float32),
        kind="stokes",
    )
    scene = Scene(root=Path("<ellipsoid>"), meta={"format": "tpmvs-scene/1"}, thermal=modality)
    return scene, np.stack(normals), np.stack(depth)


@pytest.fixture(scope="module")
def ell():
    return ellipsoid_scene()


def test_emission_dolp_is_the_emission_model_for_warm_and_cold_objects():
    rng = np.random.default_rng(0)
    theta = rng.uniform(0, 1.4, (2, 8, 8))
    masks = np.zeros((2, 8, 8), bool)
    masks[:, 2:6, 2:6] = True
    for b in (B_OBJ, 30.0):  # warmer and colder than the room
        rho = model_dolp(theta, ETA)
        s0 = np.where(masks, EPS * b + (1 - EPS) * B_ENV, B_ENV)
        s1 = np.where(masks, rho * EPS * (b - B_ENV), 0.0)
        st = np.stack([s0, s1, np.zeros_like(s1)], -1)
        dolp, b_env = ps.emission_dolp(st, masks)
        assert b_env == pytest.approx(B_ENV)
        np.testing.assert_allclose(dolp[masks], rho[masks], rtol=1e-9)
        assert (dolp[~masks] == 0).all()


def test_emission_dolp_names_bad_input():
    with pytest.raises(InputError, match="stokes"):
        ps.emission_dolp(np.zeros((2, 8, 8, 4)), np.zeros((2, 8, 8), bool))
    with pytest.raises(InputError, match="background"):
        ps.emission_dolp(np.zeros((2, 8, 8, 3)), np.ones((2, 8, 8), bool))
    st = np.ones((2, 8, 8, 3))
    st[1, 3, 3, 2] = np.nan
    masks = np.zeros((2, 8, 8), bool)
    masks[:, 2:6, 2:6] = True
    with pytest.raises(InputError, match=r"non-finite Stokes.*view\(s\) \[1\]"):
        ps.emission_dolp(st, masks)
    # a dead pixel outside the masks is ignored; all of them dead is an error
    st = np.where(masks[..., None], 2.0, 1.0) * np.ones((2, 8, 8, 3))
    st[0, 0, 0, 0] = np.nan
    dolp, b_env = ps.emission_dolp(st, masks)
    assert b_env == 1.0 and np.isfinite(dolp).all()
    st[:, ~masks[0], 0] = np.nan
    with pytest.raises(InputError, match="no finite s0 in the background"):
        ps.emission_dolp(st, masks)
    with pytest.raises(InputError, match="carve_eta"):
        ps.zenith_maps(np.zeros((2, 8, 8, 3)), np.eye(8, dtype=bool)[None].repeat(2, 0), 1.0)


def test_one_normal_candidate_is_the_true_normal(ell):
    scene, n_true, _ = ell
    mod = scene.thermal
    views = ViewSet.from_modality(mod, "cpu", torch.float64)
    zen = torch.as_tensor(ps.zenith_maps(mod.stokes, mod.masks, ETA))
    cand = ps.normal_candidates(views, torch.as_tensor(mod.aolp, dtype=torch.float64), zen).numpy()
    m = mod.masks
    n_true = n_true[m]
    err = [
        np.degrees(np.arccos(np.clip((cand[m][:, k : k + 3] * n_true).sum(-1), -1, 1)))
        for k in (0, 3)
    ]
    err = np.minimum(*err)
    # float32 AoLP/Stokes and the grazing-angle DoLP clip: ~0.1° typical
    assert np.median(err) < 0.2
    assert np.percentile(err, 95) < 1.5


def test_fused_points_lie_on_the_ellipsoid(ell):
    scene, _, _ = ell
    mod = scene.thermal
    views = ViewSet.from_modality(mod, "cpu", torch.float32)
    cfg = ps.SweepConfig(eta=ETA)  # the defaults
    zen = torch.as_tensor(ps.zenith_maps(mod.stokes, mod.masks, ETA))
    cand = ps.normal_candidates(views, torch.as_tensor(mod.aolp), zen)
    maps = ps.depth_maps(views, cand, cfg)
    fused = ps.fuse(views, maps, cfg)
    swept = sum(len(m["depth"]) for m in maps)
    assert len(fused["points"]) > 0.3 * swept
    x = fused["points"].double().numpy() * views.scale + views.offset
    # distance to the ellipsoid, to first order: (|x/a| - 1) / |grad|
    q = np.linalg.norm(x / AXES, axis=1)
    g = np.linalg.norm(x / AXES**2, axis=1) / q
    dist = np.abs(q - 1) / g
    px = 0.4 / float(views.K[0, 0, 0]) * 1.0  # one pixel at the object's distance (m)
    assert np.median(dist) < 0.5 * px
    assert np.percentile(dist, 95) < 2.0 * px


def test_first_basin_takes_the_nearest_consistent_depth():
    inf = 30.0
    # two minima: the near one within the slack of the far one, then not; one minimum
    cost = torch.tensor(
        [
            [inf, 9.0, 2.5, 2.0, 9.0, inf, 1.0, 4.0],
            [inf, 9.0, 4.5, 4.0, 9.0, inf, 1.0, 4.0],
            [inf, inf, inf, 7.0, 3.0, 5.0, inf, inf],
        ]
    )
    assert ps._first_basin(cost, 2.0).tolist() == [3, 6, 4]
    # a slack of 0 is the global minimum
    assert ps._first_basin(cost, 0.0).tolist() == cost.argmin(1).tolist()


def _behind_front_px(views, fused, axes):
    """How far (pixels) each fused point lies behind the first surface on its own ray."""
    x = fused["points"].double().numpy() * views.scale + views.offset
    c = views.centers[fused["view"]].double().numpy() * views.scale + views.offset
    d = (x - c) / np.linalg.norm(x - c, axis=1, keepdims=True)
    oa, da = c / axes, d / axes
    a, b, q = (da * da).sum(1), (oa * da).sum(1), (oa * oa).sum(1) - 1
    first = (-b - np.sqrt(np.clip(b * b - a * q, 0, None))) / a  # the near root
    return (np.linalg.norm(x - c, axis=1) - first) / (0.4 / float(views.K[0, 0, 0]))


@pytest.mark.parametrize("axes", [AXES, np.full(3, 0.04)], ids=["ellipsoid", "sphere"])
def test_fused_points_are_the_first_surface_along_their_own_ray(axes):
    """The far side of a convex object fits the views' normals too (on a sphere most of
    all); a point there would give a free segment through the object."""
    scene, _, _ = ellipsoid_scene(axes=axes)
    mod = scene.thermal
    views = ViewSet.from_modality(mod, "cpu", torch.float32)
    cfg = ps.SweepConfig(eta=ETA)
    zen = torch.as_tensor(ps.zenith_maps(mod.stokes, mod.masks, ETA))
    cand = ps.normal_candidates(views, torch.as_tensor(mod.aolp), zen)
    fused = ps.fuse(views, ps.depth_maps(views, cand, cfg), cfg)
    behind = _behind_front_px(views, fused, axes)
    assert behind.max() < 3.0, f"{np.mean(behind > 3):.1%} of the points lie on the far side"


@pytest.mark.parametrize("elevations", [(20.0,), (20.0, -10.0)], ids=["one-ring", "two-rings"])
def test_a_limb_is_not_free_space(elevations):
    """With a ring below the first, the underside lies on the upper views' limb: a true
    depth there projects a fraction of a pixel off their silhouettes. Read as free space
    (``mask_level=0.99``), that made the front cost more than the far side, and the far
    side's free segments run through the object (the suite's sphere: a dented
    underside). Within a pixel of the silhouette the depth is inside (0.01, as ``fast``
    with ``occluded_deg=20``): no point on the far side, with one ring or two."""
    axes = np.full(3, 0.04)
    scene, _, _ = ellipsoid_scene(axes=axes, elevations=elevations)
    mod = scene.thermal
    views = ViewSet.from_modality(mod, "cpu", torch.float32)
    zen = torch.as_tensor(ps.zenith_maps(mod.stokes, mod.masks, ETA))
    cand = ps.normal_candidates(views, torch.as_tensor(mod.aolp), zen)
    found = {}
    for level in (0.99, 0.01):
        cfg = ps.SweepConfig(eta=ETA, occluded_deg=20.0, mask_level=level)
        fused = ps.fuse(views, ps.depth_maps(views, cand, cfg), cfg)
        found[level] = (len(fused["points"]), _behind_front_px(views, fused, axes))
    (n_old, behind_old), (n_new, behind_new) = found[0.99], found[0.01]
    if len(elevations) == 2:  # 12 far-side points, up to 32 px behind, when written
        assert np.sum(behind_old > 3) >= 5
    assert behind_new.max() < 3.0
    assert n_new > 1.15 * n_old  # 6696 -> 8278 and 5316 -> 8256 points when written


class _Sphere:
    """SDF of a sphere of radius ``r`` (normalised units), for the free-space term."""

    def __init__(self, r):
        self.r = torch.tensor(float(r), requires_grad=True)

    def sdf(self, x):
        return x.norm(dim=1) - self.r


def _sphere_free_space(scene) -> ps.FreeSpace:
    """The carve term of two points on the near side of a sphere of radius 0.5
    (normalised units), seen from view 0 and view 3, margin 2 px."""
    views = ViewSet.from_modality(scene.thermal, "cpu", torch.float64)
    o = views.centers[[0, 3]]
    d = torch.nn.functional.normalize(-o, dim=1)
    b = (o * d).sum(1)
    t = -b - torch.sqrt(b * b - ((o * o).sum(1) - 0.25))
    fused = {"points": o + t[:, None] * d, "view": torch.tensor([0, 3])}
    return ps.FreeSpace(views, fused, margin_px=2.0)


def test_free_space_is_free_on_the_true_surface_and_carves_a_filled_one(ell):
    fs = _sphere_free_space(ell[0])
    assert len(fs) == 2
    assert float(fs.loss(_Sphere(0.5), 256, 0).detach()) == 0.0  # the rays end before the surface
    big = _Sphere(0.6)  # a filled field: the last part of each segment is inside it
    loss = fs.loss(big, 4096, 0)
    assert float(loss.detach()) > 0
    loss.backward()
    assert float(big.r.grad) > 0  # descending the loss shrinks the sphere
    # the same step draws the same points (a resumed run matches an unbroken one)
    torch.testing.assert_close(fs.sample(64, 7), fs.sample(64, 7))
    # the pull onto the points: zero on the surface, and towards it from either side
    assert float(fs.surface_loss(_Sphere(0.5), 64, 0).detach()) == pytest.approx(0.0, abs=1e-9)
    for r, sign in ((0.6, 1.0), (0.4, -1.0)):
        field = _Sphere(r)
        pull = fs.surface_loss(field, 64, 0)
        pull.backward()
        assert float(pull.detach()) > 0
        assert sign * float(field.r.grad) > 0  # descending moves r back to 0.5


def test_the_pull_has_a_dead_zone_in_pixels(ell):
    fs = _sphere_free_space(ell[0])
    px = fs.px  # one pixel at each point's depth (normalised units)
    torch.testing.assert_close(px[0], px[1])  # both cameras at the same distance
    for off_px, dz in ((0.8, 1.0), (2.5, 1.0), (-3.0, 1.5), (2.5, 0.0)):
        field = _Sphere(0.5 + off_px * float(px.mean()))  # the surface off_px from the points
        got = float(fs.surface_loss(field, 512, 0, deadzone_px=dz).detach())
        # closed form: the Huber (delta 1 px) of the distance beyond the dead zone
        r = (-off_px * float(px.mean()) / px).abs() - dz
        r = torch.clamp(r, min=0)
        want = torch.where(r < 1, 0.5 * r**2, r - 0.5)
        # both points are at the same distance in pixels: which ones are drawn does not matter
        assert got == pytest.approx(float(want.mean()), rel=1e-6, abs=1e-12), (off_px, dz)
    # inside the dead zone: no pull at all
    inside = fs.surface_loss(_Sphere(0.5 + 0.8 * float(px.mean())), 64, 0, deadzone_px=1.0)
    assert float(inside.detach()) == 0.0


def test_a_point_behind_a_confirmed_surface_is_dropped(ell):
    scene, _, _ = ell
    views = ViewSet.from_modality(scene.thermal, "cpu", torch.float64)
    cfg = ps.SweepConfig()
    o, d = views.rays(torch.tensor([0, 0]), torch.tensor([[40.0, 30.0], [60.0, 30.0]]))
    f = float(views.K[0, 0, 0])
    z_px = 0.5 / f  # half a normalised unit of depth in pixels' terms, at depth ~1
    front = o[0] + 0.9 * (o[0].norm()) * d[0]
    behind = front + 20 * z_px * o[0].norm() * d[0]  # same ray, ~20 px deeper
    other = o[1] + 0.9 * (o[1].norm()) * d[1]  # another pixel: nothing in front of it
    x = torch.stack([front, behind, other])
    vid = torch.tensor([3, 0, 0])  # the front point was found from another view
    keep = torch.ones(3, dtype=torch.bool)
    out = ps._behind_others(views, x, vid, keep, cfg, f)
    assert out.tolist() == [False, True, False]
    keep[0] = False  # without the confirmed front point nothing is behind anything
    assert not ps._behind_others(views, x, vid, keep, cfg, f).any()


def test_a_point_another_view_sees_through_is_dropped(ell):
    """View 5's depth at a point's projection lies 20 px beyond the point: view 5 looks
    through it (free space). Nearer, or the point's own view, or a second view asked for:
    the point stays."""
    scene, _, _ = ell
    views = ViewSet.from_modality(scene.thermal, "cpu", torch.float64)
    f = float(views.K[0, 0, 0])
    o, d = views.rays(torch.tensor([0]), torch.tensor([[40.0, 30.0]]))
    x = (o[0] + 0.9 * o[0].norm() * d[0])[None]
    keep = torch.ones(1, dtype=torch.bool)
    s = 2
    hs, ws = (views.height + s - 1) // s, (views.width + s - 1) // s

    def zmap_with(view, dz_px):
        xc = x[0] @ views.R[view].T + views.t[view]
        uv = (views.K[view] @ xc)[:2] / xc[2]
        cell = int(torch.round(uv[1] / s)) * ws + int(torch.round(uv[0] / s))
        zmap = torch.full((views.n_views, hs * ws), float("inf"), dtype=x.dtype)
        zmap[view, cell] = xc[2] + dz_px * s * xc[2] / f
        return zmap

    def dropped(zmap, vid=0, free_views=1):
        cfg = ps.SweepConfig(stride=s, free_views=free_views)
        return bool(ps._in_free_space(views, x, torch.tensor([vid]), keep, zmap, cfg, f)[0])

    assert dropped(zmap_with(5, 20.0))  # view 5 sees a surface behind the point
    assert not dropped(zmap_with(5, -20.0))  # the point is hidden from view 5: no news
    assert not dropped(zmap_with(5, 1.0))  # within tol_px: view 5 sees the point itself
    assert not dropped(zmap_with(5, 20.0), vid=5)  # its own view does not vote
    assert not dropped(zmap_with(5, 20.0), free_views=2)  # one view of the two asked


def test_a_run_with_the_carve_term_writes_its_points_and_report(ell, tmp_path):
    scene, _, _ = ell
    res = reconstruct(scene, tmp_path, tiny(lambda_carve=50.0, carve_points=64))
    assert res.steps == 10
    cfg = json.loads((tmp_path / "config.json").read_text())
    rep = cfg["carve_report"]
    assert 0 < rep["kept"] <= rep["swept"]
    pts = trimesh.load(tmp_path / "carve_points.ply").vertices
    assert len(pts) == rep["kept"]
    q = np.linalg.norm(pts / AXES, axis=1)
    assert np.median(np.abs(q - 1)) < 0.02  # on the ellipsoid, in world coordinates
    hist = json.loads((tmp_path / "history.json").read_text())
    assert all("carve" in h for h in hist)


def test_the_sweep_gets_the_trainers_options(ell, tmp_path, monkeypatch):
    """``carve_*`` options of the run reach the sweep's :class:`SweepConfig` unchanged."""
    seen = []
    real = ps.depth_maps

    def spy(views, normals, cfg, progress=None):
        seen.append(cfg)
        return real(views, normals, cfg, progress)

    monkeypatch.setattr(ps, "depth_maps", spy)
    scene, _, _ = ell
    opts = dict(carve_neighbours=4, carve_mask_level=0.3, carve_occluded_deg=15.0, carve_eta=1.7)
    opts.update(carve_free_views=2, carve_min_sep_deg=12.5)
    reconstruct(scene, tmp_path, tiny(lambda_carve=50.0, carve_points=64, **opts))
    (cfg,) = seen
    got = (cfg.neighbours, cfg.mask_level, cfg.occluded_deg, cfg.eta, cfg.free_views)
    assert got == (4, 0.3, 15.0, 1.7, 2)
    assert cfg.min_sep_deg == 12.5


def _ring_views(n_views, elevations=(20.0,)):
    scene, _, _ = ellipsoid_scene(n_views=n_views, width=32, height=24, elevations=elevations)
    return ViewSet.from_modality(scene.thermal, "cpu", torch.float64)


def _angles(views, ref, ids) -> np.ndarray:
    """Degrees between view ``ref``'s direction to the origin and those of ``ids``."""
    d = torch.nn.functional.normalize(views.centers, dim=1)
    return np.degrees(np.arccos(np.clip((d[ids] @ d[ref]).numpy(), -1, 1)))


def test_spread_neighbours_keep_the_baseline_of_a_sparser_ring():
    v24, v48 = _ring_views(24), _ring_views(48)
    # 24 views, on one ring or two, are 14 degrees or more apart: the same list, in order
    for views in (v24, _ring_views(24, (20.0, -10.0))):
        assert torch.equal(ps.neighbours(views, 6, 10.0), ps.neighbours(views, 6))
    # 48 on a ring: every other view, at the angles of the 24-view ring's neighbours
    spread = ps.neighbours(v48, 6, 10.0)
    assert sorted(j % 2 for j in spread[0].tolist()) == [0] * 6
    np.testing.assert_allclose(
        np.sort(_angles(v48, 0, spread[0])), np.sort(_angles(v24, 0, ps.neighbours(v24, 6)[0]))
    )
    # the 6 nearest of 48 span half of that baseline
    nearest = _angles(v48, 0, ps.neighbours(v48, 6)[0])
    assert nearest.max() < 0.55 * _angles(v48, 0, spread[0]).max()
    # too few views far enough apart: the nearest fill the list, none twice, never itself
    wide = ps.neighbours(v24, 6, 40.0)
    assert all(len(set(r)) == 6 and v not in r for v, r in enumerate(wide.tolist()))


def test_the_pull_follows_its_schedule(ell, tmp_path):
    """``lambda_points`` holds, falls linearly over ``points_fade`` and is off from
    ``points_until`` on (closed form); in a run, the log has the term only before."""
    from tpmvs.recon.config import TrainConfig
    from tpmvs.recon.step import points_weight

    cfg = TrainConfig(lambda_points=0.2, points_until=0.6, points_fade=0.2)
    got = [points_weight(cfg, s) for s in (0.0, 0.4, 0.5, 0.55, 0.6, 0.9)]
    assert got == pytest.approx([0.2, 0.2, 0.1, 0.05, 0.0, 0.0])
    assert points_weight(cfg.replace(points_fade=0.0), 0.59) == 0.2  # a step at until
    assert points_weight(TrainConfig(lambda_points=0.3), 0.999) == 0.3  # default: always on
    floor = cfg.replace(points_floor=0.25)  # falls to 0.05 and stays there
    got = [points_weight(floor, s) for s in (0.0, 0.4, 0.5, 0.6, 0.9)]
    assert got == pytest.approx([0.2, 0.2, 0.125, 0.05, 0.05])
    scene, _, _ = ell
    reconstruct(scene, tmp_path, tiny(lambda_points=1.0, points_until=0.5, carve_points=64))
    hist = json.loads((tmp_path / "history.json").read_text())
    assert len(hist) == 10
    assert [("points" in h) for h in hist] == [True] * 5 + [False] * 5


def test_few_points_shrink_the_carve_weights(ell, tmp_path):
    """``carve_ref_points``: the weight is kept / ref below ref (closed form), and 1 at or
    above it, where the run is the same as without the rule (identity)."""
    scene, _, _ = ell
    cfg = tiny(lambda_carve=50.0, lambda_points=1.0, carve_points=64)
    runs = {}
    for name, ref in (("off", 0), ("low", 1), ("high", 10**9)):
        reconstruct(scene, tmp_path / name, cfg.replace(carve_ref_points=ref))
        rep = json.loads((tmp_path / name / "config.json").read_text())["carve_report"]
        runs[name] = rep, json.loads((tmp_path / name / "history.json").read_text())
    kept = runs["off"][0]["kept"]
    assert kept > 1
    assert runs["off"][0]["weight"] == runs["low"][0]["weight"] == 1.0
    assert runs["high"][0]["weight"] == pytest.approx(kept / 10**9)

    def losses(hist):
        return [{k: v for k, v in h.items() if k != "train_s"} for h in hist]

    assert losses(runs["low"][1]) == losses(runs["off"][1])  # the same losses, step by step
    assert runs["high"][1][-1]["total"] != runs["off"][1][-1]["total"]


@pytest.mark.parametrize(
    "bad",
    [
        {"lambda_carve": -1.0},
        {"lambda_points": float("nan")},
        {"lambda_carve": 1.0, "carve_eta": 0.9},
        {"lambda_points": 1.0, "carve_margin_px": -1.0},
        {"lambda_points": 1.0, "points_fade": -0.1},
        {"lambda_points": 1.0, "points_until": float("nan")},
        {"lambda_carve": 1.0, "carve_ref_points": -1},
        {"lambda_carve": 1.0, "carve_occluded_deg": -5.0},
        {"lambda_carve": 1.0, "carve_mask_level": 1.0},
        {"lambda_carve": 1.0, "carve_mask_level": -0.5},
        {"lambda_carve": 1.0, "carve_neighbours": 2},
        {"lambda_carve": 1.0, "carve_neighbours": 6.5},
        {"lambda_carve": 1.0, "carve_free_views": -1},
        {"lambda_carve": 1.0, "carve_free_views": 1.5},
        {"lambda_carve": 1.0, "carve_min_sep_deg": -1.0},
    ],
)
def test_bad_carve_options_are_named(ell, tmp_path, bad):
    with pytest.raises(InputError, match=list(bad)[-1]):  # the bad option, by name
        reconstruct(ell[0], tmp_path, tiny(**bad))


def test_without_stokes_the_carve_term_is_skipped_with_a_warning(ell, tmp_path, capsys):
    """``fast`` has the term on; a scene of AoLP maps only (MVAS's) still reconstructs."""
    import dataclasses

    scene, _, _ = ell
    maps_only = dataclasses.replace(scene.thermal, stokes=None, kind="aolp_png")
    scene = dataclasses.replace(scene, thermal=maps_only)
    res = reconstruct(scene, tmp_path, tiny(lambda_carve=50.0, carve_points=64))
    assert res.steps == 10
    rep = json.loads((tmp_path / "config.json").read_text())["carve_report"]
    assert rep["skipped"] is True and "Stokes" in rep["warning"]
    assert not (tmp_path / "carve_points.ply").exists()
    assert "depth from polarization needs Stokes" in capsys.readouterr().err


@pytest.mark.parametrize("method", ["idr", "mvas"])
def test_the_baselines_run_without_the_carve_term(ell, tmp_path, method):
    """``fast`` has the term on, and ``tpmvs benchmark`` gives the baselines the same
    preset: IDR has no AoLP, and MVAS reads visible light, whose DoLP is not the
    emission's. Both run, without the term, and say why in ``config.json``."""
    import dataclasses

    import tpmvs.baselines  # noqa: F401  (registers mvas and idr)

    scene, _, _ = ell
    st = scene.thermal.stokes.copy()
    st[..., 0] += np.linspace(0.0, 5.0, st.shape[2], dtype=np.float32)  # IDR needs shading
    scene = dataclasses.replace(scene, thermal=dataclasses.replace(scene.thermal, stokes=st))
    if method == "mvas":  # the thermal images standing in for a visible modality
        scene = dataclasses.replace(
            scene, visible=dataclasses.replace(scene.thermal, name="visible"), thermal=None
        )
    cfg = tiny(lambda_carve=50.0, carve_points=64, method=method)
    cfg = cfg.replace(modality="visible" if method == "mvas" else "thermal")
    res = reconstruct(scene, tmp_path, cfg)
    assert res.steps == 10
    rep = json.loads((tmp_path / "config.json").read_text())["carve_report"]
    assert rep["skipped"] is True and method in rep["reason"]
    assert not (tmp_path / "carve_points.ply").exists()


def test_view_mean_leaves_out_occluded_neighbours_only():
    cfg = ps.SweepConfig(cap_deg=30.0)
    e = torch.tensor([[1.0, 2.0, 30.0, 25.0, 3.0, 4.0], [1.0, 30.0, 30.0, 30.0, 30.0, 2.0]])
    inside = torch.ones_like(e, dtype=torch.bool)
    # off: the plain mean of all six
    assert torch.allclose(ps._view_mean(e, inside, cfg), e.mean(1))
    cfg.occluded_deg = 20.0
    # the walls (30°, 25°) are left out; the second depth has two views left: below min_views
    assert torch.allclose(ps._view_mean(e, inside, cfg), torch.tensor([2.5, 30.0]))
    # a neighbour that sees no object there is free space: it counts, with cap_deg
    inside[0, 0] = False
    assert torch.allclose(ps._view_mean(e, inside, cfg)[0], torch.tensor((30 + 2 + 3 + 4) / 4))
    cfg.min_views = 2
    assert torch.allclose(ps._view_mean(e, torch.ones_like(inside), cfg)[1], torch.tensor(1.5))


def test_leaving_out_occluded_views_finds_the_surface_behind_a_wall():
    """A ball beside the ellipsoid hides part of it from some neighbours (the wall of a
    concavity). With every neighbour in the mean, the hidden part keeps few points; left
    out, more of it is found, and the points still lie on the two surfaces."""
    ball = (np.array([0.06, 0.03, 0.0]), 0.012)
    scene, _, _ = ellipsoid_scene(ball=ball)
    mod = scene.thermal
    views = ViewSet.from_modality(mod, "cpu", torch.float32)
    zen = torch.as_tensor(ps.zenith_maps(mod.stokes, mod.masks, ETA))
    cand = ps.normal_candidates(views, torch.as_tensor(mod.aolp), zen)
    px = 0.4 / float(views.K[0, 0, 0])
    found, worst = [], []
    for occluded in (0.0, 20.0):
        cfg = ps.SweepConfig(eta=ETA, occluded_deg=occluded)
        fused = ps.fuse(views, ps.depth_maps(views, cand, cfg), cfg)
        x = fused["points"].double().numpy() * views.scale + views.offset
        q = np.linalg.norm(x / AXES, axis=1)
        d_ell = np.abs(q - 1) / (np.linalg.norm(x / AXES**2, axis=1) / q)
        d_ball = np.abs(np.linalg.norm(x - ball[0], axis=1) - ball[1])
        worst.append(np.percentile(np.minimum(d_ell, d_ball), 95) / px)
        # the ellipsoid near the ball: the part some views lose behind it
        near = np.linalg.norm(x - ball[0], axis=1) < ball[1] + 0.02
        found.append(int(np.sum((d_ell < px) & near)))
    assert found[1] > 1.3 * found[0], found  # 112 -> 179 points when written
    assert max(worst) < 1.0, worst  # px, 95th percentile: 0.62 and 0.66


def test_points_outside_a_silhouette_are_dropped_and_surface_points_kept(ell):
    """``outside_hull``: the ellipsoid's own surface points stay (they lie inside every
    mask, to the binary mask's half pixel), the same points moved 4 px outwards along
    their normal leave the mask of the view that sees them at its limb and go."""
    scene, _, _ = ell
    views = ViewSet.from_modality(scene.thermal, torch.device("cpu"))
    rng = np.random.default_rng(0)
    u = rng.normal(size=(2000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    x = u * AXES  # on the ellipsoid (world = normalised × scale, centre 0)
    n = x / AXES**2
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    side = np.abs(n[:, 2]) < 0.3  # normals a view of the 20° ring sees edge-on
    x, n = x[side], n[side]
    px = 0.4 / float(views.K[0, 0, 0])  # one pixel at the object's distance (world)
    to_norm = lambda w: torch.as_tensor(w / views.scale).to(views.K)  # noqa: E731
    on = ps.outside_hull(views, to_norm(x), 1.5)
    out = ps.outside_hull(views, to_norm(x + 4 * px * n), 1.5)
    inner = ps.outside_hull(views, to_norm(x - 2 * px * n), 0.0)
    assert not on.any() and not inner.any()
    assert out.all()
    assert not ps.outside_hull(views, to_norm(x + 4 * px * n), 6.0).any()  # within margin
