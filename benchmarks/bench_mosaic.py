"""Rotating polarizer against a single-shot thermal mosaic camera on the same object.

    python benchmarks/bench_mosaic.py aolp [--mesh PATH] [--views 24] [--netd K] [--subpixels S]
        [--noisy SCENE ...]
    python benchmarks/bench_mosaic.py table NAME=SCENE:RUN ...
    python benchmarks/bench_mosaic.py figure SCENE [--view 0] [--out PNG]
    python benchmarks/bench_mosaic.py speed [--width 640 --height 512]

``aolp``: simulates (in memory, noise-free unless ``--netd``) the object seen by the
rotating polarizer (320×256) and by mosaic sensors (640×512 and 320×256 raw; superpixel,
centred and bilinear demosaicing), and prints the AoLP error against the azimuth φ of
the ground-truth normals, near edges and in the interior. Edges: object pixels within 2
px (pixels of a 320-wide image) of the silhouette or of a normal discontinuity
(neighbouring GT normals more than 30° apart: occluding contours inside the silhouette,
creases). Only pixels with zenith θ > 20° count (below, φ hardly changes the signal).
``--noisy`` adds the same numbers for scene folders on disk (their stored, noisy
images).

``table``: Chamfer and normal error of reconstructions (``RUN/metrics.json`` from
``tpmvs evaluate``) beside the scene's AoLP errors, one row per ``NAME``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy import ndimage

from tpmvs.geometry import pixel_grid, pixel_rays
from tpmvs.polarimetry import aolp, stokes_from_polarizer_images
from tpmvs.simulate import Sensor, SimConfig, load_object, simulate_scene

SPOT = Path(__file__).resolve().parents[2] / "shared" / "data" / "meshes" / "spot.obj"

SETUPS = {  # name: (raw sensor W, H, mosaic, demosaic, frames averaged)
    "rotating 320x256": (320, 256, False, "superpixel", 1),
    "mosaic 640x512 superpixel -> 320x256": (640, 512, True, "superpixel", 1),
    "mosaic 640x512 superpixel, 4 frames (the rotating polarizer's time)": (
        640,
        512,
        True,
        "superpixel",
        4,
    ),
    "mosaic 640x512 centred -> 320x256": (640, 512, True, "centred", 1),
    "mosaic 640x512 bilinear -> 640x512": (640, 512, True, "bilinear", 1),
    "mosaic 320x256 superpixel -> 160x128": (320, 256, True, "superpixel", 1),
    "mosaic 320x256 centred -> 160x128": (320, 256, True, "centred", 1),
    "mosaic 320x256 bilinear -> 320x256": (320, 256, True, "bilinear", 1),
}


def edge_band(masks: np.ndarray, normals_cam: np.ndarray, width: int) -> np.ndarray:
    """``(N, H, W)`` bool: object pixels within 2 px (of a 320-wide image) of the
    silhouette or of a jump of more than 30° between neighbouring GT normals."""
    jump = np.zeros_like(masks)
    for axis in (1, 2):
        dot = np.nansum(normals_cam * np.roll(normals_cam, 1, axis=axis), axis=-1)
        j = (dot < np.cos(np.deg2rad(30))) & masks & np.roll(masks, 1, axis=axis)
        jump |= j | np.roll(j, -1, axis=axis)
    seeds = (~masks) | jump
    px = width / 320.0  # distances in pixels of a 320-wide image
    dist = np.stack([ndimage.distance_transform_edt(~s) for s in seeds]) / px
    return masks & (dist <= 2.0)


def aolp_errors(stokes, masks, normals_world, cameras) -> dict[str, float]:
    """Mean and median AoLP error (degrees) against GT φ, edges vs interior."""
    n = len(cameras)
    h, w = masks.shape[1:]
    ncam = np.stack([normals_world[i] @ cameras[i].R.T for i in range(n)])
    phi = np.arctan2(ncam[..., 1], ncam[..., 0]) % np.pi
    grid = pixel_grid(w, h).reshape(-1, 2)
    cos_t = np.stack(
        [
            -(pixel_rays(grid, c.K, c.R, c.t)[1].reshape(h, w, 3) * normals_world[i]).sum(-1)
            for i, c in enumerate(cameras)
        ]
    )
    ok = masks & np.isfinite(phi) & (cos_t < np.cos(np.deg2rad(20)))
    d = np.abs(np.asarray(aolp(stokes), np.float64) - phi) % np.pi
    err = np.rad2deg(np.minimum(d, np.pi - d))
    edge = edge_band(masks, ncam, w)
    out = {}
    for name, sel in (("edge", ok & edge), ("interior", ok & ~edge)):
        out[f"{name}_mean"] = float(err[sel].mean())
        out[f"{name}_median"] = float(np.median(err[sel]))
        out[f"{name}_px"] = int(sel.sum())
    return out


def run_aolp(args: argparse.Namespace) -> None:
    mesh = load_object(args.mesh, size_m=0.15)
    print("| setup | scene px | edge px/view | AoLP err edge mean / median (°) | interior |")
    print("| --- | --- | --- | --- | --- |")
    for name, (w, h, mos, dem, n_avg) in SETUPS.items():
        if n_avg > 1 and args.netd == 0:
            continue  # averaging changes nothing without noise
        sensor = Sensor(width=w, height=h, pitch_um=12.0 * 320 / w)
        config = SimConfig(
            n_views=args.views,
            sensor=sensor,
            netd_K=args.netd,
            thermal_mosaic=mos,
            mosaic_demosaic=dem,
            n_average=n_avg,
            subpixels=args.subpixels,
        )
        scene = simulate_scene(mesh, None, config, progress=False)
        th = scene.thermal
        stokes = th.stokes  # noise-free (what the sensor measures without noise)
        if args.netd > 0:
            stokes = stokes_from_polarizer_images(th.images, th.angles_rad)
        e = aolp_errors(stokes, th.masks, scene.gt.thermal_normals, th.cameras)
        what = f"NETD {1e3 * args.netd:g} mK" if args.netd > 0 else "noise-free"
        if args.subpixels > 1:
            what += f", {args.subpixels}x{args.subpixels} rays per pixel"
        print(_row(f"{name}, {what}", th, e, args.views))
    for path in args.noisy:
        from tpmvs.data import load_scene

        scene = load_scene(path)
        th = scene.thermal
        e = aolp_errors(th.stokes, th.masks, scene.gt.thermal_normals, th.cameras)
        print(_row(f"`{path}` (noisy, as stored)", th, e, th.n_views))


def _row(name, th, e, views) -> str:
    return (
        f"| {name} | {th.width}x{th.height} | {e['edge_px'] / views:.0f} | "
        f"{e['edge_mean']:.2f} / {e['edge_median']:.2f} | "
        f"{e['interior_mean']:.2f} / {e['interior_median']:.2f} |"
    )


def run_table(args: argparse.Namespace) -> None:
    from tpmvs.data import load_scene

    print(
        "| setup | scene px | Chamfer (% diag) | normal MAE / median (°) "
        "| AoLP err edge / interior (° mean) |"
    )
    print("| --- | --- | --- | --- | --- |")
    for item in args.runs:
        name, rest = item.split("=", 1)
        scene_dir, run_dir = rest.split(":", 1)
        m = json.loads((Path(run_dir) / "metrics.json").read_text())
        scene = load_scene(scene_dir)
        th = scene.thermal
        e = aolp_errors(th.stokes, th.masks, scene.gt.thermal_normals, th.cameras)
        print(
            f"| {name} | {th.width}x{th.height} | {100 * m['chamfer_rel']:.4f} | "
            f"{m['normal_mae_deg']:.2f} / {m.get('normal_median_deg', float('nan')):.2f} | "
            f"{e['edge_mean']:.2f} / {e['interior_mean']:.2f} |"
        )


def aolp_error_map(stokes, mask, normals_world, camera) -> np.ndarray:
    """``(H, W)`` AoLP error (degrees) against the GT normal's azimuth; NaN off the
    object."""
    ncam = normals_world @ camera.R.T
    phi = np.arctan2(ncam[..., 1], ncam[..., 0]) % np.pi
    d = np.abs(np.asarray(aolp(stokes), np.float64) - phi) % np.pi
    return np.where(mask, np.rad2deg(np.minimum(d, np.pi - d)), np.nan)


def run_figure(args: argparse.Namespace) -> None:
    """One view of a superpixel mosaic scene: the AoLP error of superpixel and of
    centred demosaicing of the same raw frame, side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tpmvs.data import load_scene
    from tpmvs.polarimetry.mosaic import demosaic, mosaic

    scene = load_scene(args.scene)
    th, v = scene.thermal, args.view
    mos = (th.meta or {}).get("mosaic") or {}
    if mos.get("demosaic") != "superpixel":
        raise SystemExit(f"{args.scene}: needs a superpixel mosaic scene (its raw frame)")
    layout = tuple(tuple(r) for r in mos["layout"])
    raw = mosaic(np.asarray(th.images[v], np.float64), layout)
    mask, nw, cam = np.asarray(th.masks[v], bool), scene.gt.thermal_normals[v], th.cameras[v]
    maps = {}
    for method in ("superpixel", "centred"):
        d = demosaic(raw, layout, method)
        st = stokes_from_polarizer_images(d.images, d.angles_rad)
        maps[method] = aolp_error_map(st, mask, nw, cam)
    rows, cols = np.where(mask)
    pad = 6
    crop = (slice(max(rows.min() - pad, 0), rows.max() + pad + 1),
            slice(max(cols.min() - pad, 0), cols.max() + pad + 1))  # fmt: skip
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.2), constrained_layout=True)
    for ax, (method, e) in zip(axes, maps.items()):
        im = ax.imshow(e[crop], cmap="magma", vmin=0, vmax=30, interpolation="nearest")
        ax.set_title(f"{method}: mean {np.nanmean(e):.1f}°, median {np.nanmedian(e):.1f}°")
        ax.set_axis_off()
    fig.colorbar(im, ax=axes, shrink=0.8, label="AoLP error against the true azimuth (°)")
    fig.suptitle(f"{Path(args.scene).name}, view {v}: one raw mosaic frame, two demosaicings")
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


def run_speed(args: argparse.Namespace) -> None:
    """Milliseconds per raw frame of each demosaicing (mean of ``--repeat`` calls)."""
    import time

    from tpmvs.polarimetry.mosaic import DEMOSAIC_METHODS, demosaic

    raw = np.random.default_rng(0).normal(size=(args.height, args.width))
    print(f"| method | ms per {args.width}x{args.height} raw frame |")
    print("| --- | --- |")
    for method in DEMOSAIC_METHODS:
        demosaic(raw, method=method)  # warm
        t = time.perf_counter()
        for _ in range(args.repeat):
            demosaic(raw, method=method)
        print(f"| {method} | {1e3 * (time.perf_counter() - t) / args.repeat:.1f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("aolp", help="AoLP error near edges vs interior, noise-free setups")
    a.add_argument("--mesh", default=str(SPOT), help="mesh file (y-up OBJ) or a built-in")
    a.add_argument("--views", type=int, default=24, help="turntable views")
    a.add_argument(
        "--netd", type=float, default=0.0, help="NETD per frame, K (default 0: noise-free)"
    )
    a.add_argument("--noisy", nargs="*", default=[], help="scene folders to evaluate too")
    a.add_argument(
        "--subpixels", type=int, default=1,
        help="rays per (raw) pixel side (SimConfig.subpixels; default 1): 3 mixes object "
        "and room in edge pixels as a lens's blur does, for every setup alike",
    )  # fmt: skip
    a.set_defaults(func=run_aolp)
    t = sub.add_parser("table", help="reconstruction metrics beside AoLP errors")
    t.add_argument("runs", nargs="+", metavar="NAME=SCENE:RUN", help="a row")
    t.set_defaults(func=run_table)
    f = sub.add_parser("figure", help="AoLP error maps of superpixel and centred demosaicing")
    f.add_argument("scene", help="a superpixel mosaic scene (bench_suite.py --mosaic superpixel)")
    f.add_argument("--view", type=int, default=0, help="view index (default 0)")
    f.add_argument("--out", default="mosaic_centred.png", help="PNG to write")
    f.set_defaults(func=run_figure)
    sp = sub.add_parser("speed", help="time of each demosaicing per raw frame")
    sp.add_argument("--width", type=int, default=640)
    sp.add_argument("--height", type=int, default=512)
    sp.add_argument("--repeat", type=int, default=50)
    sp.set_defaults(func=run_speed)
    args = ap.parse_args()
    args.func(args)


if __name__ == "__main__":
    main()
