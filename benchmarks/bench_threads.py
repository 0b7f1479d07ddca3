"""Seconds per training step of the ``fast`` preset against CPU threads and load.

One scene, a short run per condition (a fresh process each, so that OpenMP reads
its environment): torch's default thread count (what the trainer did before the
thread policy), one thread, two threads with passive OpenMP waiting, and the
trainer's default now (``cpu_threads=None``); first on an idle machine, then with
two competing single-threaded jobs. Needs the whole machine::

    cpuslot --all python benchmarks/bench_threads.py --scene /tmp/13/vase24 --json /tmp/13/t.json

Prints a Markdown table (s/step, CPU s/step, threads used, load average).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

CONDITIONS = {
    "torch default (before)": ({}, "torch"),
    "--threads 1": ({}, 1),
    "2 threads, OMP_WAIT_POLICY=PASSIVE": ({"OMP_WAIT_POLICY": "PASSIVE"}, 2),
    "default now (cpu_threads=None)": ({}, None),
}
"""label → (extra environment, cpu_threads: a count, None, or "torch" for torch's own)."""

HOG = "import numpy as np\na = np.random.rand(300, 300)\nwhile True:\n    a @ a\n"
"""A competing job: one core of matrix products (single-threaded BLAS)."""


def worker(scene: str, out: str, steps: int, threads: str) -> None:
    """Train ``steps`` steps of ``fast``; print s/step over the steps after the 5th."""
    import torch

    from tpmvs.data import load_scene
    from tpmvs.recon.config import preset
    from tpmvs.recon.trainer import reconstruct

    n = torch.get_num_threads() if threads == "torch" else None
    if threads not in ("torch", "None"):
        n = int(threads)
    cfg = preset("fast").replace(
        epochs=1, steps_per_epoch=steps, log_every=5, progress=False, normal_maps=False,
        mesh_resolution=32, cpu_threads=n,
    )  # fmt: skip
    marks = []
    reconstruct(load_scene(scene, modalities=("thermal",)), out, cfg,
                callback=lambda step, t, field: marks.append((step, t)))  # fmt: skip
    (s0, t0), (s1, t1) = marks[0], marks[-1]
    print(json.dumps({"s_per_step": (t1 - t0) / (s1 - s0), "threads": torch.get_num_threads()}))


def run_condition(label: str, args: argparse.Namespace, tag: str) -> dict:
    extra, threads = CONDITIONS[label]
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    env.update(extra)
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    cmd = [sys.executable, __file__, "--worker", str(threads), "--scene", str(args.scene),
           "--steps", str(args.steps), "--out", str(args.work / f"{tag}-{len(label)}")]  # fmt: skip
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode:
        raise SystemExit(f"{label}: worker failed\n{p.stderr[-2000:]}")
    r = json.loads(p.stdout.strip().splitlines()[-1])
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    r.update(label=label, load=tag, loadavg_1min=round(load, 2), process_wall_s=round(wall, 1),
             process_cpu_s=round(cpu, 1))  # fmt: skip
    print(f"{tag:6s} {label:36s} {r['s_per_step']:.3f} s/step, {r['threads']} threads, "
          f"process {wall:.0f} s wall {cpu:.0f} s CPU, load {load:.2f}", flush=True)  # fmt: skip
    return r


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", type=Path, required=True, help="a 24-view 320x256 scene")
    ap.add_argument("--steps", type=int, default=25, help="steps per condition (25)")
    ap.add_argument("--work", type=Path, default=Path("/tmp/13/threads"), help="run folders")
    ap.add_argument("--json", type=Path, default=None, help="write the rows here")
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--out", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker is not None:
        worker(str(args.scene), args.out, args.steps, args.worker)
        return
    rows = [run_condition(label, args, "idle") for label in CONDITIONS]
    one = {k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    env = {**os.environ, **one}
    hogs = [subprocess.Popen([sys.executable, "-c", HOG], env=env) for _ in range(2)]
    try:
        time.sleep(3)
        rows += [run_condition(label, args, "loaded") for label in CONDITIONS]
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    lines = [
        "| machine | threads setting | threads used | s/step | CPU s per wall s | load (1 min) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        cpu = r["process_cpu_s"] / r["process_wall_s"]
        lines.append(f"| {r['load']} | {r['label']} | {r['threads']} | {r['s_per_step']:.3f} | "
                     f"{cpu:.2f} | {r['loadavg_1min']} |")  # fmt: skip
    print("\n".join(lines))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
