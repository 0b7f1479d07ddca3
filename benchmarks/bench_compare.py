"""The paper's comparison (thermal TSC vs visible MVAS vs thermal IDR) on simulated
objects, with one training budget for all methods.

Runs ``tpmvs benchmark`` (or reuses a finished run with ``--resume``), then writes
``benchmarks/results/compare.md`` (command, machine, date, table) and
``docs/figures/compare.png``::

    nice python benchmarks/bench_compare.py --out /tmp/compare            # ~1 h, 2-core CPU
    nice python benchmarks/bench_compare.py --out /tmp/compare --resume   # re-draw only
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import shutil
from pathlib import Path

import numpy as np
import torch

from tpmvs.evaluate.benchmark import run_benchmark

ROOT = Path(__file__).resolve().parents[1]
OBJECTS = "vase,bottle,tumbler,spot"
METHODS = "tpmvs,mvas,idr"
MARK = "<!-- discussion -->"


def _bold(x: float, best: float) -> str:
    return f"**{x:.2f}**" if x == best else f"{x:.2f}"


def seed_table(runs: list[list[dict]], seeds: list[int]) -> str:
    """Chamfer (mm) and normal MAE (°) of every seed and their mean, best mean in bold."""
    if len(runs) < 2:
        return ""
    by = {}
    for rows in runs:
        for r in rows:
            by.setdefault((r["object"], r["method"]), []).append(r)
    means = {
        k: (np.mean([r["chamfer"] for r in v]) * 1e3, np.mean([r["normal_mae_deg"] for r in v]))
        for k, v in by.items()
    }
    s = ", ".join(str(x) for x in seeds)
    out = [
        f"\n## Across seeds ({s}): scenes and training re-drawn per seed\n",
        f"| object | method | Chamfer (mm), seeds {s} | mean | normal MAE (°), seeds {s} | mean |",
        "|---|---|---|---|---|---|",
    ]
    for (obj, m), v in by.items():
        best_cd = min(c for (o, _), (c, _) in means.items() if o == obj)
        best_ne = min(e for (o, _), (_, e) in means.items() if o == obj)
        cd, ne = means[(obj, m)]
        cds = " / ".join(f"{r['chamfer'] * 1e3:.2f}" for r in v)
        nes = " / ".join(f"{r['normal_mae_deg']:.2f}" for r in v)
        out.append(f"| {obj} | {m} | {cds} | {_bold(cd, best_cd)} | {nes} | {_bold(ne, best_ne)} |")
    return "\n".join(out) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, nargs="+", required=True, help="one folder per seed")
    ap.add_argument("--seeds", type=int, nargs="+", default=None, help="seeds (0 1 ...)")
    ap.add_argument("--objects", default=OBJECTS)
    ap.add_argument("--methods", default=METHODS)
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--resume", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    seeds = args.seeds or list(range(len(args.out)))
    if len(seeds) != len(args.out):
        ap.error("give one --out folder per seed")
    runs = [
        run_benchmark(
            args.objects.split(","),
            args.methods.split(","),
            out,
            preset=args.preset,
            seed=seed,
            resume=args.resume,
        )
        for out, seed in zip(args.out, seeds)
    ]
    rows, args.out = runs[0], args.out[0]
    fig = ROOT / "docs" / "figures" / "compare.png"
    fig.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(args.out / "figure.png", fig)
    cfg = json.loads((args.out / "benchmark.json").read_text())
    tc = cfg["train_config"]
    steps = tc["epochs"] * tc["steps_per_epoch"]
    cmd = (
        f"nice tpmvs benchmark --objects {args.objects} --methods {args.methods} "
        f"--preset {args.preset} --threads {args.threads} --out OUT"
    )
    bp = cfg["bench_preset"]
    f = tc["field"]
    th, vi = bp["thermal_size"], bp["visible_size"]
    text = f"""# Comparison: thermal TSC (tpmvs) vs visible MVAS vs thermal IDR

- Command: `{cmd}` (or `nice python benchmarks/bench_compare.py --out OUT`)
- Machine: 2-core CPU dev box, no GPU, shared with other jobs; torch {torch.__version__},
  {args.threads} thread. Date: {datetime.date.today()}.
- Budget, the same for every method: {steps} steps of {tc["batch_pixels"]} pixels, seed
  {cfg["seed"]}; `{cfg["bench_preset"]["train"]}` training preset (MLP {f["depth"]}×{f["width"]},
  {f["n_freqs"]} frequencies), identical configs but for `method`/`modality`.
- Scenes: {bp["views"]} turntable views; thermal {th[0]}×{th[1]} px (NETD 40 mK);
  visible {vi[0]}×{vi[1]} px from Mitsuba ({bp["visible_spp"]} spp), material per object.
- Metrics after ICP, on the thermal ground-truth views: Chamfer = mean of the two directed
  mean point-to-surface distances ({bp["eval_points"]} samples per surface), F-score at 1% of
  the GT bounding-box diagonal, normal MAE over all GT pixels of all views. Best per object
  in bold.

{(args.out / "table.md").read_text()}
Figure (first seed, thermal view 0; best per object in magenta):

![comparison](../../docs/figures/compare.png)

Raw numbers: `OUT/results.csv` ({len(rows)} rows).
{seed_table(runs, seeds)}"""
    md = ROOT / "benchmarks" / "results" / "compare.md"
    if md.is_file() and MARK in md.read_text():  # keep the hand-written discussion
        text += MARK + md.read_text().split(MARK, 1)[1]
    tmp = md.with_suffix(".tmp")
    tmp.write_text(text)
    os.replace(tmp, md)
    print(f"wrote {md} and {fig}")


if __name__ == "__main__":
    main()
