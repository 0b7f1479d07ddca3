"""The benchmark grid with the ``local`` and the ``ray`` executor, back to back.

The 4-object comparison (vase, bottle, tumbler, spot × tpmvs, mvas, idr) with
the ``fast`` benchmark budget, cut to ``--steps`` training steps per cell (and
128³ marching cubes, 20 000 Chamfer samples), one thread per cell: first
``local`` (one cell after another), then ``ray`` with two workers on a local
Ray cluster, on the same scenes. Prints the wall times,
their ratio, whether both tables agree, and an estimate of the full grid (480
steps, 3 seeds) on N nodes from the measured per-cell times::

    cpuslot python benchmarks/bench_scale.py --work /tmp/13/grid --simulate-only
    cpuslot --all python benchmarks/bench_scale.py --work /tmp/13/grid --steps 120
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import shutil
import time
from pathlib import Path

import numpy as np

from tpmvs.evaluate.benchmark import BENCH_PRESETS, _simulate, parse_object, run_benchmark

OBJECTS = ["vase", "bottle", "tumbler", "spot"]
METHODS = ["tpmvs", "mvas", "idr"]
FULL_STEPS = 480
"""Steps of a full ``fast`` cell (24 epochs × 20)."""


def simulate(work: Path, objects: list[str]) -> None:
    bp = BENCH_PRESETS["fast"]
    for name in objects:
        t = time.perf_counter()
        _simulate(parse_object(name), work / "scenes" / name, bp, 0, True, {})
        print(f"scene {name}: {time.perf_counter() - t:.0f} s", flush=True)


def cell_times(out: Path) -> list[dict]:
    """Per cell: wall s, training s, and s/step between the first and last log record."""
    rows = []
    for rec_path in sorted(out.glob("runs/*/*/cell.json")):
        rec = json.loads(rec_path.read_text())
        hist = json.loads((rec_path.parent / "history.json").read_text())
        (a, b) = hist[0], hist[-1]
        s_step = (b["train_s"] - a["train_s"]) / max(1, b["step"] - a["step"])
        rows.append({"key": rec["key"], "wall_s": rec["wall_s"], "train_s": rec["train_s"],
                     "steps": rec["steps"], "s_per_step": s_step})  # fmt: skip
    return rows


def run(work: Path, executor: str, steps: int, mesh_res: int) -> tuple[float, list[dict]]:
    out = work / executor
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    (out / "scenes").symlink_to(work / "scenes", target_is_directory=True)
    t = time.perf_counter()
    rows = run_benchmark(
        OBJECTS, METHODS, out, preset="fast", seed=0,
        overrides={"epochs": 1, "steps_per_epoch": steps, "cpu_threads": 1, "log_every": 10,
                   "mesh_resolution": mesh_res},
        resume=True, figure=False, executor=executor, retries=0, progress=True,
        executor_options={"workers": 2, "cpus_per_cell": 1}, log=lambda s: None,
    )  # fmt: skip
    return time.perf_counter() - t, rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, required=True, help="scenes/, local/, ray/ go here")
    ap.add_argument("--steps", type=int, default=120, help="training steps per cell (120)")
    ap.add_argument("--mesh-resolution", type=int, default=128, help="marching cubes (128)")
    ap.add_argument("--eval-points", type=int, default=20_000, help="Chamfer samples (20000)")
    ap.add_argument("--simulate-only", action="store_true", help="only simulate the scenes")
    ap.add_argument("--objects", default=",".join(OBJECTS), help="scenes to simulate")
    args = ap.parse_args()
    simulate(args.work, args.objects.split(","))
    if args.simulate_only:
        return
    # evaluating a short run's rough mesh is slow (point_to_surface on far points)
    BENCH_PRESETS["fast"] = dataclasses.replace(BENCH_PRESETS["fast"], eval_points=args.eval_points)
    import os

    load0 = os.getloadavg()
    wall_local, rows_local = run(args.work, "local", args.steps, args.mesh_resolution)
    load1 = os.getloadavg()
    wall_ray, rows_ray = run(args.work, "ray", args.steps, args.mesh_resolution)
    load2 = os.getloadavg()
    keys = ("chamfer", "normal_mae_deg", "fscore")
    diff = max(abs(a[k] - b[k]) / max(abs(a[k]), 1e-12)
               for a, b in zip(rows_local, rows_ray) for k in keys)  # fmt: skip
    times = {ex: cell_times(args.work / ex) for ex in ("local", "ray")}
    for ex, ts in times.items():
        print(f"{ex}: per cell mean wall {np.mean([t['wall_s'] for t in ts]):.1f} s, "
              f"train {np.mean([t['train_s'] for t in ts]):.1f} s, "
              f"{np.mean([t['s_per_step'] for t in ts]):.3f} s/step")  # fmt: skip
    # a packed node: the ray cells, two at once on the two cores
    cell_wall = float(np.mean([t["wall_s"] for t in times["ray"]]))
    s_step = float(np.mean([t["s_per_step"] for t in times["ray"]]))
    full_cell = cell_wall + (FULL_STEPS - args.steps) * s_step
    n_cells = len(OBJECTS) * len(METHODS) * 3
    print(f"local: {wall_local:.0f} s, ray (2 workers): {wall_ray:.0f} s, "
          f"ratio local/ray {wall_local / wall_ray:.2f}")  # fmt: skip
    print(f"load averages (1/5/15 min) before local {load0}, before ray {load1}, after {load2}")
    print(f"status local {[r['status'] for r in rows_local].count('done')} done, "
          f"ray {[r['status'] for r in rows_ray].count('done')} done; "
          f"largest relative metric difference local vs ray: {diff:.2e}")  # fmt: skip
    print(f"per cell ({args.steps} steps): mean wall {cell_wall:.1f} s, "
          f"{s_step:.3f} s/step; full cell ({FULL_STEPS} steps) ≈ {full_cell:.0f} s")  # fmt: skip
    for cores in (2, 8, 16):
        for nodes in (1, 2, 4, 8):
            slots = nodes * cores
            est = math.ceil(n_cells / slots) * full_cell
            print(f"estimate: full grid ({n_cells} cells) on {nodes} node(s) × {cores} cores, "
                  f"1 cell per core: ≈ {est / 60:.0f} min")  # fmt: skip
    print(json.dumps({"wall_local_s": wall_local, "wall_ray_s": wall_ray, "cells": times,
                      "loads": [load0, load1, load2], "max_rel_diff": diff}))  # fmt: skip


if __name__ == "__main__":
    main()
