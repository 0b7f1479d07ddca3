"""``tpmvs evaluate OUT SCENE``: metrics of a reconstruction against ground truth."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="compare OUT/mesh.ply with the scene's ground truth; write OUT/metrics.json",
        description=(
            "Align OUT/mesh.ply to SCENE/gt/mesh.ply (ICP, as the paper does, or none), "
            "then compute the Chamfer distance (mean of the two directed mean "
            "point-to-surface distances, scene units), precision/recall/F-score at a "
            "threshold, and the mean normal angular error over the thermal views. "
            "Writes OUT/metrics.json and OUT/eval/normal_error_<iii>.png. Unless "
            "--no-regions: where the error lives (by height band, by the number of views "
            "that see the surface, by curvature; the Chamfer distance on the observed "
            "surface), OUT/eval/error.ply (the GT mesh with per-vertex signed error) and "
            "OUT/eval/error_render.png."
        ),
    )
    p.add_argument("out", type=Path, metavar="OUT", help="reconstruction folder with mesh.ply")
    p.add_argument("scene", type=Path, metavar="SCENE", help="scene folder with gt/")
    p.add_argument("--align", choices=("icp", "none"), default="icp", help="alignment (icp)")
    p.add_argument("--mesh", type=Path, default=None, help="evaluate this mesh, not OUT/mesh.ply")
    p.add_argument("--points", type=int, default=50_000, help="samples per surface (50000)")
    p.add_argument(
        "--threshold-rel",
        type=float,
        default=0.01,
        help="F-score threshold as a fraction of the GT bounding-box diagonal (0.01)",
    )
    p.add_argument("--no-maps", action="store_true", help="skip the error-map PNGs")
    p.add_argument(
        "--no-regions",
        action="store_true",
        help="skip the per-region diagnostics, error.ply and error_render.png (faster)",
    )
    p.add_argument("--seed", type=int, default=0, help="sampling seed (0)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tpmvs.errors import InputError
    from tpmvs.evaluate import evaluate_run

    if args.points < 100:
        raise InputError("--points", f"must be at least 100, got {args.points}")
    if not args.threshold_rel > 0:
        raise InputError("--threshold-rel", f"must be positive, got {args.threshold_rel}")
    m = evaluate_run(
        args.out,
        args.scene,
        align=args.align,
        mesh_path=args.mesh,
        n_points=args.points,
        threshold_rel=args.threshold_rel,
        error_maps=not args.no_maps,
        regions=not args.no_regions,
        seed=args.seed,
    )
    u = m["units"]
    print(
        f"chamfer {m['chamfer']:.4g} {u} ({100 * m['chamfer_rel']:.3g}% of diagonal), "
        f"F-score {m['fscore']:.3f} at {m['threshold']:.3g} {u}, "
        f"normal MAE {m['normal_mae_deg']:.2f} deg (median {m['normal_median_deg']:.2f}, "
        f"coverage {100 * m['coverage']:.1f}%), alignment {m['alignment']['kind']} "
        f"({m['alignment']['rotation_deg']:.2f} deg)"
    )
    if "regions" in m:
        obs = m["chamfer_observed_rel"]
        obs_text = "n/a" if obs is None else f"{100 * obs:.3g}%"
        print(
            f"observed surface: chamfer {obs_text} of diagonal; "
            f"{100 * m['unobserved_share']:.1f}% of the GT surface is seen by no view "
            f"(signed error map: {Path(args.out) / 'eval' / 'error.ply'})"
        )
    print(f"wrote {Path(args.out) / 'metrics.json'}")
    return 0
