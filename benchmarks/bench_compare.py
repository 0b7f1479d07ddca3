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

import torch

from tpmvs.evaluate.benchmark import run_benchmark

ROOT = Path(__file__).resolve().parents[1]
OBJECTS = "vase,bottle,tumbler,spot"
METHODS = "tpmvs,mvas,idr"
MARK = "<!-- discussion -->"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--objects", default=OBJECTS)
    ap.add_argument("--methods", default=METHODS)
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--resume", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rows = run_benchmark(
        args.objects.split(","),
        args.methods.split(","),
        args.out,
        preset=args.preset,
        resume=args.resume,
    )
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
![comparison](../../docs/figures/compare.png)

Raw numbers: `OUT/results.csv` ({len(rows)} rows).
"""
    md = ROOT / "benchmarks" / "results" / "compare.md"
    if md.is_file() and MARK in md.read_text():  # keep the hand-written discussion
        text += MARK + md.read_text().split(MARK, 1)[1]
    tmp = md.with_suffix(".tmp")
    tmp.write_text(text)
    os.replace(tmp, md)
    print(f"wrote {md} and {fig}")


if __name__ == "__main__":
    main()
