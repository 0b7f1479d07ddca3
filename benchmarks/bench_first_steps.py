"""The first iterations of a preset, one line each: losses, share of rays that hit, CPU time.

Used to diagnose the `paper` preset's early Eikonal spike
(`benchmarks/results/recon.md`, "The paper preset's first iterations")::

    python benchmarks/bench_first_steps.py /tmp/spot /tmp/probe.json 40 --preset paper
    python benchmarks/bench_first_steps.py /tmp/spot /tmp/probe.json 40 --preset paper \\
        --set batch_pixels=1024 --set lr=1e-4

Writes the rows as JSON to OUT after every iteration (so a killed probe keeps them).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_fast import apply_overrides


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("out", type=Path, help="JSON file of the per-iteration rows")
    ap.add_argument("iterations", type=int)
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)

    from tpmvs.data.io import load_scene
    from tpmvs.recon.config import preset
    from tpmvs.recon.trainer import Run

    torch.set_num_threads(args.threads)
    scene = load_scene(args.scene, modalities=("thermal",))
    cfg = apply_overrides(preset(args.preset), args.set)
    cfg.progress = False
    run = Run(scene, cfg, torch.device("cpu"))
    print(f"{run.steps_per_epoch} iterations per epoch, {run.total_steps} in all", flush=True)
    rows = []
    for i in range(args.iterations):
        c = time.process_time()
        logs = run.train_step()
        rows.append({"iteration": i, "cpu_s": time.process_time() - c, **(logs or {"nan": 1})})
        print(i, {k: round(v, 4) for k, v in rows[-1].items()}, flush=True)
        tmp = args.out.with_suffix(".tmp")
        tmp.write_text(json.dumps({"preset": args.preset, "set": args.set, "rows": rows}, indent=1))
        tmp.replace(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
