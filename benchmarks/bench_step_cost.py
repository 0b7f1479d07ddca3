"""Seconds per training step of a preset's variants, interleaved in one process.

Each variant is the preset with some ``--set`` overrides. All variants are built
first (their sweeps and set-up are not timed), then trained in turns of
``--steps`` steps, ``--rounds`` times, so that a change in the machine's load
hits them alike; the best round of each is reported, and the ratio to the first.
Accuracy is not measured here (``bench_suite.py`` does that).

Example (what the pull onto the sweep's points costs ``fast`` per step; it is on
for the first 60 % of the steps)::

    python benchmarks/bench_step_cost.py /tmp/s/cache/spot__v24_e20 \\
        "no pull:lambda_points=0" "fast:" "no carve, no pull:lambda_points=0,lambda_carve=0"
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from datetime import datetime, timezone
from pathlib import Path

import torch


def parse_variant(text: str) -> tuple[str, list[str]]:
    label, sep, sets = text.partition(":")
    if not sep or not label:
        raise SystemExit(f"variant {text!r}: expected LABEL:KEY=VALUE,KEY=VALUE (or LABEL:)")
    return label, [s for s in sets.split(",") if s]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", help="a tpmvs scene folder")
    ap.add_argument("variants", nargs="+", help="LABEL:KEY=VALUE,KEY=VALUE (the first is 1.00)")
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--steps", type=int, default=10, help="steps per turn (default 10)")
    ap.add_argument("--rounds", type=int, default=4, help="turns per variant (default 4)")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    args = ap.parse_args(argv)

    from tpmvs.data.io import load_scene
    from tpmvs.recon.config import preset, with_overrides
    from tpmvs.recon.trainer import Run

    torch.set_num_threads(args.threads)
    scene = load_scene(args.scene, modalities=("thermal",))
    runs = {}
    for text in args.variants:
        label, sets = parse_variant(text)
        cfg = with_overrides(preset(args.preset), sets)
        cfg.progress, cfg.cpu_threads = False, args.threads
        runs[label] = Run(scene, cfg, torch.device("cpu"))
    times: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(args.rounds):
        for label, run in runs.items():
            t = time.perf_counter()
            for _ in range(args.steps):
                run.train_step()
            times[label].append((time.perf_counter() - t) / args.steps)
    best = {k: min(v) for k, v in times.items()}
    first = best[next(iter(best))]
    when = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    print(f"{Path(args.scene).name}, {args.preset}, {args.threads} thread(s), best of "
          f"{args.rounds} turns of {args.steps} steps; {platform.node()}, {os.cpu_count()} "
          f"cores, load {os.getloadavg()[0]:.1f}, {when}")  # fmt: skip
    print("| variant | s/step | ratio |")
    print("|---|---|---|")
    for label, s in best.items():
        print(f"| {label} | {s:.3f} | {s / first:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
