"""The radius profile of a reconstructed surface of revolution against its ground truth.

For the built-in and stress objects (all surfaces of revolution about the z axis),
the error of a reconstruction as a function of height says what the per-region
tables cannot: whether a straight wall came out leaning (a cone), where a groove
or a ledge pulls the surface in or out. At each of ``--heights`` heights, rays
from the axis outwards at ``--azimuths`` angles meet the GT mesh and each run's
mesh (the outermost hit); the signed radius error, in % of the bounding-box
diagonal, is reduced over azimuth to its median (the axisymmetric part) and its
spread (the rest).

    python benchmarks/bench_profile.py --scene /tmp/s/cache/grooved__v24_e20 \\
        fast=/tmp/s9/occ20_m2/grooved other=/tmp/run/grooved --out grooved_profile.png

Prints, per run, the mean |error| and the lean of each straight run of the wall
(from the fitted slope of the error over the run: the tilt of its normals, degrees,
negative downwards), and
writes the figure if ``--out`` is given.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import trimesh


def radius_profile(mesh: trimesh.Trimesh, axis_xy, heights, n_az: int) -> np.ndarray:
    """``(len(heights), n_az)`` outermost radius of ``mesh`` along horizontal rays from
    the axis; NaN where a ray meets nothing."""
    az = np.linspace(0, 2 * np.pi, n_az, endpoint=False)
    Z, A = np.meshgrid(heights, az, indexing="ij")
    d = np.stack([np.cos(A.ravel()), np.sin(A.ravel()), np.zeros(A.size)], 1)
    far = 2.0 * float(np.linalg.norm(mesh.extents)) + 1.0
    axis = np.stack([np.full(Z.size, axis_xy[0]), np.full(Z.size, axis_xy[1]), Z.ravel()], 1)
    loc, ray, _ = mesh.ray.intersects_location(axis + far * d, -d, multiple_hits=False)
    r = np.full(Z.size, np.nan)
    r[ray] = np.linalg.norm((loc - axis[ray])[:, :2], axis=1)
    return r.reshape(Z.shape)


def straight_runs(r_gt: np.ndarray, tol: float, min_len: int = 4):
    """Index ranges where the GT radius stays constant within ``tol`` (vertical walls)."""
    runs, start = [], 0
    for i in range(1, len(r_gt) + 1):
        if i == len(r_gt) or abs(r_gt[i] - r_gt[start]) > tol:
            if i - start >= min_len:
                runs.append((start, i))
            start = i
    return runs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", required=True, help="scene folder with gt/mesh.ply")
    ap.add_argument("runs", nargs="+", metavar="NAME=DIR", help="run folders with mesh.ply")
    ap.add_argument("--heights", type=int, default=160)
    ap.add_argument("--azimuths", type=int, default=64)
    ap.add_argument("--out", type=Path, help="write the figure here (PNG)")
    a = ap.parse_args(argv)
    gt_path = Path(a.scene) / "gt" / "mesh.ply"
    if not gt_path.is_file():
        print(f"error: {gt_path}: no ground-truth mesh", file=sys.stderr)
        return 2
    gt = trimesh.load(gt_path, force="mesh")
    diag = float(np.linalg.norm(gt.extents))
    axis = gt.bounds.mean(0)[:2]
    lo, hi = gt.bounds[:, 2]
    z = np.linspace(lo + 0.005 * (hi - lo), hi - 0.02 * (hi - lo), a.heights)
    r_gt = np.nanmedian(radius_profile(gt, axis, z, a.azimuths), 1)
    runs = straight_runs(r_gt, tol=1e-4 * diag)
    curves = {}
    for item in a.runs:
        name, sep, folder = item.partition("=")
        mesh_path = Path(folder) / "mesh.ply"
        if not sep or not mesh_path.is_file():
            print(f"error: {item!r}: need NAME=DIR with DIR/mesh.ply", file=sys.stderr)
            return 2
        r = radius_profile(trimesh.load(mesh_path, force="mesh"), axis, z, a.azimuths)
        e = 100 * (r - r_gt[:, None]) / diag
        med, spread = np.nanmedian(e, 1), np.nanstd(e, 1)
        curves[name] = (med, spread)
        leans = []
        for i, j in runs:
            k = np.isfinite(med[i:j])
            slope = np.polyfit(z[i:j][k], med[i:j][k] * diag / 100, 1)[0] if k.sum() > 2 else 0
            leans.append(-np.degrees(np.arctan(slope)))  # r growing with z: normals lean down
        lean = ", ".join(
            f"z {z[i] - lo:.3f}-{z[j - 1] - lo:.3f}: {d:+.1f}°"
            for (i, j), d in zip(runs, leans, strict=True)
        )
        print(f"{name}: mean |error| {np.nanmean(np.abs(e)):.3f} % of the diagonal; "
              f"walls lean (normal tilt, - down) {lean or 'no straight wall'}")  # fmt: skip
    if a.out:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 5), sharey=True,
                                       gridspec_kw={"width_ratios": [1, 2]})  # fmt: skip
        ax0.plot(100 * r_gt / diag, z - lo, "k")
        ax0.set_xlabel("GT radius (% of the diagonal)")
        ax0.set_ylabel("height (scene units)")
        for name, (med, spread) in curves.items():
            (line,) = ax1.plot(med, z - lo, label=name)
            ax1.fill_betweenx(z - lo, med - spread, med + spread, color=line.get_color(),
                              alpha=0.15)  # fmt: skip
        for i, j in runs:
            ax1.axhspan(z[i] - lo, z[j - 1] - lo, color="0.9", zorder=0)
        ax1.axvline(0, color="k", lw=0.8)
        ax1.set_xlabel("radius error, median over azimuth ± spread (% of the diagonal)")
        ax1.legend()
        ax1.set_title("grey bands: straight walls of the GT")
        fig.suptitle(f"radius profile: {Path(a.scene).name}")
        fig.tight_layout()
        a.out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(a.out, dpi=110)
        print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
