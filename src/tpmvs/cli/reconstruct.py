"""``tpmvs reconstruct SCENE OUT``: fit the SDF of a scene and write a mesh."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "reconstruct",
        help="reconstruct a mesh from a scene folder (neural SDF + TSC)",
        description=(
            "Fit a neural SDF to the AoLP images and masks of a scene (the paper's "
            "TSC + silhouette + Eikonal losses, or a baseline) and write "
            "OUT/mesh.ply (world units), OUT/config.json, OUT/checkpoints/, "
            "OUT/normals/ (normal map of every view and a comparison with the input AoLP) "
            "and OUT/confidence.png/.ply (where the polarization data hold the surface: "
            "grey where less than one view's worth of AoLP does, yellow where the AoLP "
            "disagrees with it; no ground truth needed)."
        ),
    )
    p.add_argument("scene", type=Path, metavar="SCENE", help="scene folder (tpmvs-scene/1)")
    p.add_argument("out", type=Path, metavar="OUT", help="run folder to write")
    p.add_argument(
        "--preset",
        default="fast",
        help="fast (CPU, minutes; default) | small (the paper's MLP at CPU size) "
        "| paper (SPEC §4, meant for a GPU)",
    )
    p.add_argument("--method", default=None, help="tpmvs | mvas | idr (default: tpmvs)")
    p.add_argument("--modality", default=None, help="thermal | visible (default: thermal)")
    p.add_argument("--device", default=None, help="auto | cpu | cuda (default: auto)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoints")
    p.add_argument("--max-minutes", type=float, default=None, help="wall-clock cap on training")
    p.add_argument("--epochs", type=int, default=None, help="override the preset's epochs")
    p.add_argument("--batch-pixels", type=int, default=None, help="pixels per iteration")
    p.add_argument("--mesh-resolution", type=int, default=None, help="marching-cubes grid size")
    p.add_argument("--seed", type=int, default=None, help="random seed")
    p.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch CPU threads (default: the cores other jobs leave free, re-counted "
        "every 10 s of training; OMP_NUM_THREADS when set)",
    )
    p.add_argument("--config", type=Path, default=None, help="JSON file of option overrides")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one TrainConfig option (repeatable; dots for nested ones), "
        "e.g. --set lr=1e-4 --set surface_points=detached --set field.width=256",
    )
    p.add_argument("--tensorboard", action="store_true", help="write a TensorBoard log")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def build_config(args: argparse.Namespace):
    """The preset, then ``--config`` overrides, then the individual flags."""
    from tpmvs._safe_json import read_json
    from tpmvs.recon.config import TrainConfig, merge_dicts, preset, with_overrides

    cfg = preset(args.preset)
    if args.config is not None:
        overrides = read_json(args.config)
        cfg = TrainConfig.from_dict(merge_dicts(cfg.to_dict(), overrides))
    if args.overrides:
        cfg = with_overrides(cfg, args.overrides)
    flags = {
        "method": args.method,
        "modality": args.modality,
        "device": args.device,
        "max_minutes": args.max_minutes,
        "epochs": args.epochs,
        "batch_pixels": args.batch_pixels,
        "mesh_resolution": args.mesh_resolution,
        "seed": args.seed,
        "cpu_threads": args.threads,
    }
    cfg = cfg.replace(**{k: v for k, v in flags.items() if v is not None})
    if args.tensorboard:
        cfg.tensorboard = True
    if args.no_progress:
        cfg.progress = False
    return cfg


def run(args: argparse.Namespace) -> int:
    from tpmvs.data import load_scene
    from tpmvs.recon.trainer import reconstruct

    cfg = build_config(args)
    scene = load_scene(args.scene, modalities=(cfg.modality,))
    result = reconstruct(scene, args.out, cfg, resume=args.resume)
    print(f"wrote {result.mesh_path} ({result.steps} steps, {result.wall_s:.0f} s)")
    if result.confidence is not None:
        from tpmvs.recon.confidence import summary_line

        print(summary_line(result.confidence, Path(args.out) / "confidence.png"))
    return 0
