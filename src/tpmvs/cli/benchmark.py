"""``tpmvs benchmark``: the paper's comparison (objects × methods) in one command."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    from tpmvs.evaluate.benchmark import BENCH_PRESETS, OBJECTS

    p = subparsers.add_parser(
        "benchmark",
        help="simulate objects, run methods with one budget, write a table and a figure",
        description=(
            "For each object: simulate a scene (thermal + visible polarization with the "
            "object's material), train each method with the same steps and pixels "
            "(tpmvs and idr on thermal, mvas on visible), evaluate on the thermal "
            "ground truth (ICP, Chamfer, normal error). Writes OUT/results.csv, "
            "OUT/table.md and OUT/figure.png."
        ),
    )
    p.add_argument(
        "--objects",
        default="vase,bottle,tumbler,spot",
        help=f"comma-separated names ({', '.join(OBJECTS)}), mesh paths, each optionally "
        "':material' (plastic, ceramic, glass, black_plastic, conductor)",
    )
    p.add_argument("--methods", default="tpmvs,mvas,idr", help="comma-separated (tpmvs,mvas,idr)")
    p.add_argument(
        "--preset",
        choices=sorted(BENCH_PRESETS),
        default="cpu",
        help="budget: tiny (tests), cpu (small MLP, 12 views 160×128; default), "
        "fast (fast preset, 24 views 320×256), paper (SPEC §4)",
    )
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--epochs", type=int, default=None, help="override the preset's epochs")
    p.add_argument("--steps-per-epoch", type=int, default=None, help="override steps per epoch")
    p.add_argument("--pixels", type=int, default=None, help="override pixels per step")
    p.add_argument("--seed", type=int, default=0, help="seed of scenes and training (0)")
    p.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch CPU threads (default: the cores not busy at the start)",
    )
    p.add_argument("--resume", action="store_true", help="reuse scenes and finished runs in OUT")
    p.add_argument("--no-figure", action="store_true", help="skip OUT/figure.png")
    p.add_argument("--device", default=None, help="cpu | cuda (a Ray task then asks for 1 GPU)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar over cells")
    from tpmvs.cli.batch import add_executor_options

    add_executor_options(p, resume=False)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tpmvs.errors import InputError
    from tpmvs.evaluate.benchmark import run_benchmark

    if args.threads is not None:
        if args.threads < 1:
            raise InputError("--threads", f"must be at least 1, got {args.threads}")
        import torch

        torch.set_num_threads(args.threads)
    overrides = {}
    for key, name in (
        ("epochs", "epochs"),
        ("steps_per_epoch", "steps_per_epoch"),
        ("batch_pixels", "pixels"),
    ):
        v = getattr(args, name)
        if v is not None:
            if v < 1:
                raise InputError(f"--{name.replace('_', '-')}", f"must be at least 1, got {v}")
            overrides[key] = v
    if args.threads is not None:
        overrides["cpu_threads"] = args.threads
    if args.device is not None:
        overrides["device"] = args.device
    cuda = (args.device or "").startswith("cuda")
    rows = run_benchmark(
        [s for s in args.objects.split(",") if s],
        [s for s in args.methods.split(",") if s],
        args.out,
        preset=args.preset,
        seed=args.seed,
        overrides=overrides,
        resume=args.resume,
        figure=not args.no_figure,
        executor=args.executor,
        retries=args.retries,
        progress=not args.no_progress,
        executor_options={"address": args.address, "workers": args.workers,
                          "cpus_per_cell": args.cpus_per_cell, "gpus_per_cell": int(cuda)},
    )  # fmt: skip
    print((args.out / "table.md").read_text())
    failed = sum(r["status"] != "done" for r in rows)
    print(
        f"wrote {args.out / 'results.csv'} ({len(rows)} rows, {failed} failed), table.md"
        + ("" if args.no_figure else ", figure.png")
    )
    return 0 if failed == 0 else 1
