"""How well the polarimetric sweep places surface points (``tpmvs.recon.polsweep``).

For every object of the shape suite (its cached scenes, ``bench_suite.py``): the
depth maps of all views and their fusion with the default ``SweepConfig``, then
the fused points against the GT mesh: the share of swept pixels kept, the
distance to the GT surface in pixels (median, p90), the share more than 3 px
*inside* the object and more than 3 px outside, the share more than 3 px behind
the first GT surface along the point's own ray (the far side: such a point's free
segment crosses the object; a point just inside the surface carves its skin),
and the seconds on one thread. With
``--cavity``, the emitted DoLP over the emission model's, for the pixels whose GT
point lies inside the cup and for the others (why the cup's opening cannot be
carved). With ``--per-pixel``, view 0's best depths before fusion, from the AoLP
alone (TSC) and from the AoLP and DoLP (the sweep): the share within 1 px of GT.

    cpuslot python benchmarks/bench_polsweep.py --cache /tmp/s/cache --objects spot cup
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
import trimesh

from tpmvs.data.io import load_scene
from tpmvs.recon import phase as ph
from tpmvs.recon import polsweep as ps
from tpmvs.render.views import ViewSet


def pixel_size(views: ViewSet, points: np.ndarray) -> float:
    """One pixel (world units) at the median distance of ``points`` from the cameras."""
    c = views.centers.double().numpy() * views.scale + views.offset
    dist = np.linalg.norm(points[:, None] - c[None], axis=2).min(1)
    return float(np.median(dist) / views.K[:, 0, 0].mean())


def evaluate(folder: Path, cfg: ps.SweepConfig, phase: str = "pixel") -> dict:
    scene = load_scene(folder, modalities=("thermal",))
    mod = scene.modality("thermal")
    views = ViewSet.from_modality(mod, "cpu", torch.float32)
    t = time.process_time()
    zen = torch.as_tensor(ps.zenith_maps(mod.stokes, mod.masks, cfg.eta))
    # the AoLP the trainer hands the sweep: `fast`'s phase rule turns reflection-dominated
    # pixels by 90° (an object colder than the room: all of them)
    signs = ph.phase_signs(mod.stokes, mod.masks, phase)
    aolp = np.asarray(ph.flip_aolp(np.asarray(mod.aolp), signs))
    normals = ps.normal_candidates(views, torch.as_tensor(aolp), zen)
    maps = ps.depth_maps(views, normals, cfg)
    fused = ps.fuse(views, maps, cfg)
    seconds = time.process_time() - t
    if len(fused["points"]) == 0:
        return {"points": 0, "kept": 0.0, "seconds": seconds}
    gt = trimesh.load(folder / "gt" / "mesh.ply")
    p = fused["points"].double().numpy() * views.scale + views.offset
    px = pixel_size(views, p)
    sd = trimesh.proximity.signed_distance(gt, p) / px  # positive inside
    # how much of the GT surface the points reach: GT samples with a point within 2 px
    from scipy.spatial import cKDTree

    g = trimesh.sample.sample_surface(gt, 20000, seed=0)[0]
    cover = float(np.mean(cKDTree(p).query(g)[0] < 2 * px))
    swept = sum(len(m["depth"]) for m in maps)
    # the far side: how far behind its own ray's first GT hit a point lies (its free
    # segment would cross the object)
    c = views.centers[fused["view"]].double().numpy() * views.scale + views.offset
    ray = p - c
    dist = np.linalg.norm(ray, axis=1)
    loc, ri, _ = gt.ray.intersects_location(c, ray / dist[:, None], multiple_hits=False)
    first = dist.copy()
    first[ri] = np.linalg.norm(loc - c[ri], axis=1)
    return {
        "cover2": cover,
        "far3": float(np.mean((dist - first) / px > 3)),
        "points": len(p),
        "kept": len(p) / swept,
        "median_px": float(np.median(np.abs(sd))),
        "p90_px": float(np.percentile(np.abs(sd), 90)),
        "inside3": float(np.mean(sd > 3)),
        "outside3": float(np.mean(sd < -3)),
        "seconds": seconds,
    }


def cavity_dolp(folder: Path) -> tuple[float, float]:
    """Median measured/model emitted DoLP (zenith > 20°) of view 0, inside the cup and out."""
    from tpmvs.physics.emission import emission_dolp

    scene = load_scene(folder, modalities=("thermal",))
    mod = scene.modality("thermal")
    views = ViewSet.from_modality(mod, "cpu", torch.float64)
    gt = trimesh.load(folder / "gt" / "mesh.ply")
    dolp, _ = ps.emission_dolp(mod.stokes, mod.masks)
    ys, xs = np.nonzero(mod.masks[0])
    uv = torch.tensor(np.stack([xs, ys], 1), dtype=torch.float64)
    o, d = views.rays(torch.zeros(len(uv), dtype=torch.long), uv)
    ow, d = o.numpy() * views.scale + views.offset, d.numpy()
    loc, ri, tri = gt.ray.intersects_location(ow, d, multiple_hits=False)
    th = np.arccos(np.clip(-(gt.face_normals[tri] * d[ri]).sum(1), 0, 1))
    ratio = dolp[0][ys[ri], xs[ri]] / np.maximum(emission_dolp(th, 1.5), 1e-6)
    c = gt.bounds.mean(0)
    r = np.hypot(loc[:, 0] - c[0], loc[:, 1] - c[1])
    lo, hi = gt.bounds[:, 2]
    # the stress cup: wall 0.04 of radius 0.3, floor 0.1 of height 0.9 (tpmvs.simulate.stress)
    r_in, floor = (0.26 + 0.015) / 0.3 * gt.bounds[1, 0], lo + 0.1 / 0.9 * (hi - lo)
    inner = (r < r_in) & (loc[:, 2] > floor) & (loc[:, 2] < hi - 1e-4)
    ok = th > np.radians(20)
    return float(np.median(ratio[inner & ok])), float(np.median(ratio[~inner & ok]))


def zenith_error(folder: Path, eta: float = 1.5) -> tuple[float, float]:
    """Median |θ − θ_GT| (degrees) over view 0's mask: from the raw DoLP, and from the
    emitted DoLP (the room's radiance taken out), both inverted for ``eta``."""
    from tpmvs.physics.emission import emission_zenith_from_dolp
    from tpmvs.polarimetry.stokes import dolp as raw_dolp

    scene = load_scene(folder, modalities=("thermal",))
    mod = scene.modality("thermal")
    views = ViewSet.from_modality(mod, "cpu", torch.float64)
    n = np.load(folder / "gt" / "thermal_normals" / "000.npy").reshape(mod.height, mod.width, 3)
    h, w = mod.height, mod.width
    uv = np.stack(np.meshgrid(np.arange(w), np.arange(h)), -1).reshape(-1, 2)
    _, d = views.rays(torch.zeros(len(uv), dtype=torch.long), torch.tensor(uv, dtype=torch.float64))
    cos = -(n.reshape(-1, 3) * d.numpy()).sum(1).reshape(h, w)
    gt = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    m = np.asarray(mod.masks[0], bool)
    top = 0.999 * (eta**2 - 1) / (eta**2 + 1)
    raw = np.clip(np.asarray(raw_dolp(np.asarray(mod.stokes[0], np.float64))), 0, top)
    theta_raw = np.degrees(emission_zenith_from_dolp(raw, eta))
    theta = np.degrees(ps.zenith_maps(mod.stokes, mod.masks, eta)[0])
    return float(np.median(np.abs(theta_raw - gt)[m])), float(np.median(np.abs(theta - gt)[m]))


def per_pixel(folder: Path, n: int = 1500) -> tuple[float, float]:
    """Share of ``n`` random mask pixels of view 0 whose best depth (no fusion) is
    within 1 px of the GT surface: (AoLP only: the TSC residual over the pixel and its
    6 neighbours; AoLP + emitted DoLP: the sweep's normal cost)."""
    from tpmvs.recon.losses import projected_tangents
    from tpmvs.render.tracing import sphere_chord

    scene = load_scene(folder, modalities=("thermal",))
    mod = scene.modality("thermal")
    views = ViewSet.from_modality(mod, "cpu", torch.float64)
    gt = trimesh.load(folder / "gt" / "mesh.ply")
    ys, xs = np.nonzero(mod.masks[0])
    pick = np.random.default_rng(0).permutation(len(ys))[:n]
    ys, xs = ys[pick], xs[pick]
    uv = torch.tensor(np.stack([xs, ys], 1), dtype=torch.float64)
    o, d = views.rays(torch.zeros(len(uv), dtype=torch.long), uv)
    ow = o.numpy() * views.scale + views.offset
    loc, ri, _ = gt.ray.intersects_location(ow, d.numpy(), multiple_hits=False)
    depth = np.full(len(uv), np.nan)
    depth[ri] = np.linalg.norm(loc - ow[ri], axis=1) / views.scale
    px = np.nanmedian(depth) / float(views.K[0, 0, 0])
    cfg = ps.SweepConfig()
    ids = torch.cat([torch.zeros(1, dtype=torch.long), ps.neighbours(views, cfg.neighbours)[0]])
    t0, t1, _, _ = sphere_chord(o, d)
    ts = t0[:, None] + (t1 - t0)[:, None] * torch.linspace(0, 1, 384, dtype=torch.float64)
    # AoLP only: smallest eigenvalue of the tangents' scatter (the best TSC residual)
    aolp = torch.as_tensor(np.asarray(mod.aolp), dtype=torch.float64)
    m = views.masks.to(torch.float64)
    dbl = torch.stack([m * torch.cos(2 * aolp), m * torch.sin(2 * aolp), m], -1)
    x = (o[:, None] + ts[..., None] * d[:, None]).reshape(-1, 3)
    xc = torch.einsum("kij,mj->mki", views.R[ids], x) + views.t[ids][None]
    h = torch.einsum("kij,mkj->mki", views.K[ids], xc)
    c = views.bilinear(dbl, h[..., :2] / xc[..., 2:].clamp_min(1e-9), ids)
    w = (c[..., 2] > 0.5).to(torch.float64)
    t = projected_tangents(0.5 * torch.atan2(c[..., 1], c[..., 0]), views.R[ids])
    scatter = torch.einsum("pk,pki,pkj->pij", w, t, t) / w.sum(1).clamp_min(1)[:, None, None]
    lam = torch.linalg.eigvalsh(scatter)[:, 0]
    lam = torch.where((w[:, 0] > 0) & (w.sum(1) >= 3), lam, torch.full_like(lam, 9.0))
    best_a = ts.gather(1, lam.reshape(len(uv), -1).argmin(1, keepdim=True))[:, 0].numpy()
    # AoLP + DoLP: the sweep itself
    zen = torch.as_tensor(ps.zenith_maps(mod.stokes, mod.masks, cfg.eta))
    normals = ps.normal_candidates(views, aolp, zen)
    maps = torch.cat([normals, views.masks[..., None].to(normals.dtype)], -1)
    nref = normals[0, torch.as_tensor(ys), torch.as_tensor(xs)]
    best_n, _ = ps._sweep(views, maps, 0, ids[1:], uv, nref, cfg)
    ok = ~np.isnan(depth)
    return (
        float(np.mean(np.abs(best_a - depth)[ok] < px)),
        float(np.mean(np.abs(best_n.numpy() - depth)[ok] < px)),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", default="/tmp/tpmvs-suite/scenes", help="bench_suite's scenes")
    ap.add_argument("--objects", nargs="+", default=None, help="objects (default: all cached)")
    ap.add_argument("--tag", default="v24_e20", help="capture tag of the cached scenes")
    ap.add_argument("--cavity", action="store_true", help="also the cup's DoLP inside and out")
    ap.add_argument(
        "--phase", default="pixel", choices=["emission", "scene", "pixel"],
        help="phase rule applied to the AoLP before the sweep (default: pixel, as in fast)",
    )  # fmt: skip
    ap.add_argument(
        "--per-pixel",
        action="store_true",
        help="also view 0's best depths without fusion, AoLP only against AoLP + DoLP",
    )
    ap.add_argument(
        "--set", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
        help="SweepConfig options, e.g. --set occluded_deg=20",
    )  # fmt: skip
    args = ap.parse_args()
    torch.set_num_threads(1)
    cache = Path(args.cache)
    names = args.objects or sorted(
        p.name.split("__")[0] for p in cache.glob(f"*__{args.tag}") if (p / "scene.json").is_file()
    )
    cfg = ps.SweepConfig()
    for kv in args.set:
        k, _, v = kv.partition("=")
        if not hasattr(cfg, k):
            raise SystemExit(f"--set {kv}: SweepConfig has no option {k!r}")
        try:
            setattr(cfg, k, type(getattr(cfg, k))(v))
        except ValueError:
            raise SystemExit(f"--set {kv}: {k} needs a {type(getattr(cfg, k)).__name__}") from None
    print(
        "| object | points | kept | GT within 2 px | median px | p90 px | >3 px inside "
        "| >3 px outside | far side > 3 px | s (1 thread) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in names:
        r = evaluate(cache / f"{name}__{args.tag}", cfg, args.phase)
        if r["points"] == 0:
            print(f"| {name} | 0 | 0.00 | 0 | — | — | — | — | — | {r['seconds']:.0f} |", flush=True)
            continue
        print(
            f"| {name} | {r['points']} | {r['kept']:.2f} | {r['cover2']:.2f} | "
            f"{r['median_px']:.2f} | {r['p90_px']:.2f} | {100 * r['inside3']:.2f} % | "
            f"{100 * r['outside3']:.2f} % | "
            f"{100 * r['far3']:.2f} % | {r['seconds']:.0f} |",
            flush=True,
        )
    if args.per_pixel:
        print(
            "\n| object | within 1 px, AoLP only | within 1 px, AoLP + DoLP "
            "| zenith error, raw DoLP | zenith error, emitted DoLP |\n|---|---|---|---|---|"
        )
        for name in names:
            a, n = per_pixel(cache / f"{name}__{args.tag}")
            zr, ze = zenith_error(cache / f"{name}__{args.tag}")
            print(
                f"| {name} | {100 * a:.0f} % | {100 * n:.0f} % | {zr:.1f}° | {ze:.1f}° |",
                flush=True,
            )
    if args.cavity and (cache / f"cup__{args.tag}").is_dir():
        inner, outer = cavity_dolp(cache / f"cup__{args.tag}")
        print(
            f"\ncup, emitted DoLP / model (view 0, zenith > 20°): inside {inner:.2f}, "
            f"outside {outer:.2f}"
        )


if __name__ == "__main__":
    main()
