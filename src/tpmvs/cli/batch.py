"""``tpmvs batch SCENES... OUT``: reconstruct many scenes (× methods × presets × seeds).

One run folder per cell under ``OUT/runs/<scene>/<method>-<preset>-s<seed>`` and
one summary table (``OUT/results.csv``, ``OUT/table.md``), on this machine or on
a Ray cluster (``--executor ray``).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_executor_options(p: argparse.ArgumentParser, resume: bool = True) -> None:
    """The options ``batch`` and ``benchmark`` share: executor, cluster, retries
    (and ``--resume`` unless the command has its own)."""
    g = p.add_argument_group("executor")
    g.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="local: one cell after another in this process (default); ray: one Ray task "
        "per cell (pip install 'tpmvs[ray]')",
    )
    g.add_argument(
        "--address",
        default=None,
        help="Ray cluster to join: 'auto' (the one `ray start` made on this machine) or "
        "HOST:PORT; without it a local cluster is started and shut down",
    )
    g.add_argument(
        "--workers",
        type=int,
        default=None,
        help="cells at once on a locally started Ray cluster (default: CPUs / --cpus-per-cell)",
    )
    g.add_argument(
        "--cpus-per-cell",
        type=float,
        default=1,
        help="CPUs each Ray task declares; its torch threads follow (default 1)",
    )
    g.add_argument(
        "--retries",
        type=int,
        default=1,
        help="extra attempts of a failing cell before it is marked failed (default 1)",
    )
    if resume:
        g.add_argument(
            "--resume", action="store_true", help="skip cells whose run folder is already done"
        )


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "batch",
        help="reconstruct many scene folders (× methods, presets, seeds) into one table",
        description=(
            "Reconstruct every scene folder given (or every scene inside a folder given) "
            "with every method, preset and seed: one run folder per cell under "
            "OUT/runs/<scene>/<method>-<preset>-s<seed> (its mesh, cell.json record, "
            "cell.log and, when the scene has ground truth, metrics.json), and one table "
            "OUT/results.csv + OUT/table.md built from the run folders. A failing cell is "
            "retried, then shown as failed with its error; it never stops the others."
        ),
    )
    p.add_argument("scenes", type=Path, nargs="+", metavar="SCENES",
                   help="scene folders, or folders holding scene folders")  # fmt: skip
    p.add_argument("out", type=Path, metavar="OUT", help="output folder (runs/ and the table)")
    p.add_argument("--methods", default="tpmvs", help="comma-separated: tpmvs, mvas, idr")
    p.add_argument("--presets", default="fast", help="comma-separated: fast, small, paper")
    p.add_argument("--seeds", default="0", help="comma-separated training seeds (default 0)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one TrainConfig option for every cell (repeatable), e.g. --set epochs=5",
    )
    p.add_argument("--device", default="cpu", help="cpu | cuda (a Ray task then asks for 1 GPU)")
    p.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch CPU threads of local cells (default: the cores not busy at the start)",
    )
    p.add_argument(
        "--eval-points",
        type=int,
        default=50_000,
        help="surface samples per mesh for the Chamfer distance (scenes with gt/ only)",
    )
    p.add_argument(
        "--no-regions",
        action="store_true",
        help="skip the per-region diagnostics of the evaluation (eval/; ~30 s per fast cell)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_executor_options(p)
    p.set_defaults(func=run)


def find_scenes(paths: list[Path]) -> list[Path]:
    """Scene folders among ``paths``: each one itself, or the scenes directly inside it.

    Raises:
        SceneError: for a path that is neither, naming it.
        InputError: for two scenes with the same folder name.
    """
    from tpmvs.errors import InputError, SceneError

    scenes: list[Path] = []
    for p in paths:
        if (p / "scene.json").is_file():
            scenes.append(p)
        elif p.is_dir() and (inner := sorted(q.parent for q in p.glob("*/scene.json"))):
            scenes += inner
        else:
            raise SceneError(p, "is neither a scene folder (scene.json) nor a folder of them")
    names = [s.name for s in scenes]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError("SCENES", f"two scenes named {dup}; give folders with distinct names")
    return scenes


def build_cells(args: argparse.Namespace, scenes: list[Path], out: Path) -> list:
    from tpmvs.errors import InputError
    from tpmvs.evaluate.benchmark import METHOD_MODALITY
    from tpmvs.executor import Cell
    from tpmvs.recon.config import preset, with_overrides

    methods = [m for m in args.methods.split(",") if m]
    bad = [m for m in methods if m not in METHOD_MODALITY]
    if bad or not methods:
        raise InputError("--methods", f"unknown {bad}; use some of {sorted(METHOD_MODALITY)}")
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s]
    except ValueError as e:
        raise InputError("--seeds", f"expected comma-separated integers, got {args.seeds!r}") from e
    presets = [s for s in args.presets.split(",") if s]
    cells = []
    for scene in scenes:
        for name in presets:
            base = preset(name)
            if args.overrides:
                base = with_overrides(base, args.overrides)
            for method in methods:
                for seed in seeds:
                    cfg = base.replace(method=method, modality=METHOD_MODALITY[method],
                                       seed=seed, device=args.device, cpu_threads=args.threads,
                                       normal_maps=False)  # fmt: skip
                    key = f"{scene.name}/{method}-{name}-s{seed}"
                    labels = {"scene": scene.name, "method": method, "preset": name, "seed": seed}
                    run_dir = str((out / "runs" / key).resolve())
                    cells.append(Cell(key, str(scene.resolve()), run_dir, cfg.to_dict(), labels,
                                      eval_points=args.eval_points, eval_seed=seed,
                                      regions=not args.no_regions))  # fmt: skip
    return cells


def run(args: argparse.Namespace) -> int:
    from tpmvs.errors import InputError
    from tpmvs.executor import markdown_table, run_grid, table_row, write_csv
    from tpmvs.executor.table import atomic_write_text

    out = args.out
    if args.threads is not None and args.threads < 1:
        raise InputError("--threads", f"must be at least 1, got {args.threads}")
    cells = build_cells(args, find_scenes(args.scenes), out)
    records = run_grid(
        cells,
        executor=args.executor,
        resume=args.resume,
        retries=args.retries,
        cpus_per_cell=args.cpus_per_cell,
        gpus_per_cell=1 if args.device.startswith("cuda") else 0,
        address=args.address,
        workers=args.workers,
        progress=not args.no_progress,
        log=print,
    )
    rows = [table_row(r) for r in records]
    write_csv(out / "results.csv", rows)
    table = markdown_table(rows, ("scene", "method", "preset", "seed"))
    atomic_write_text(out / "table.md", table)
    print(table)
    failed = sum(r["status"] != "done" for r in rows)
    print(f"wrote {out / 'results.csv'} and table.md: {len(rows) - failed} cells done, "
          f"{failed} failed")  # fmt: skip
    return 0 if failed == 0 else 1
