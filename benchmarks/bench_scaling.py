"""Time per step and peak memory of a preset against views and image size.

Each measurement runs in its own subprocess so that its peak RSS is its own.
Per scene it reports the mean time of a training step without the depth-map
refresh, the time of one refresh (amortised over ``depth_every`` steps in the
preset), and the peak RSS after ``--steps`` and after ``3 × --steps`` steps
(equal when memory does not grow with the number of steps).

Example (the table of ``benchmarks/results/fast.md``)::

    for v in 12 24 48; do tpmvs simulate vase /tmp/sc/v$v --views $v --quiet; done
    for r in "160 128" "640 512"; do tpmvs simulate vase /tmp/sc/r${r% *} --resolution $r; done
    python benchmarks/bench_scaling.py /tmp/sc/v12 /tmp/sc/v24 /tmp/sc/v48 /tmp/sc/r160 \\
        /tmp/sc/r640 --preset fast
    python benchmarks/bench_scaling.py /tmp/sc/v24 --variant visibility=trace --variant ""
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import torch


def measure(scene_dir: str, preset_name: str, overrides: list[str], steps: int) -> dict:
    """Run ``3 × steps`` training steps in this process and time them."""
    sys.path.insert(0, __file__.rsplit("/", 1)[0])
    from bench_fast import apply_overrides

    from tpmvs.data.io import load_scene
    from tpmvs.recon.config import preset
    from tpmvs.recon.trainer import Run

    scene = load_scene(scene_dir, modalities=("thermal",))
    cfg = apply_overrides(preset(preset_name), overrides)
    cfg.progress = False
    run = Run(scene, cfg, torch.device("cpu"))
    refresh = None
    if run.depth_vis is not None:
        c = time.process_time()
        run.depth_vis.refresh(run.field, 0)
        refresh = time.process_time() - c
        run.depth_vis.every = 10**9  # time the steps alone
    run.train_step()  # warm-up
    step_cpu, rss = [], []
    for _ in range(3):
        c = time.process_time()
        for _ in range(steps):
            run.train_step()
        step_cpu.append((time.process_time() - c) / steps)
        rss.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    m = run.modality
    return {"scene": scene_dir, "views": m.n_views, "width": m.width, "height": m.height,
            "mask_pixels": int(m.masks.sum()), "overrides": overrides,
            "step_cpu_s": min(step_cpu), "refresh_cpu_s": refresh,
            "rss_mb_after": {steps + 1: rss[0], 3 * steps + 1: rss[-1]},
            "threads": torch.get_num_threads()}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="+")
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--variant", action="append", default=None,
                    help="space-separated key=value overrides; repeat for several")  # fmt: skip
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    variants = args.variant or [""]
    torch.set_num_threads(args.threads)
    if args.one:
        print(json.dumps(measure(args.scenes[0], args.preset, variants[0].split(), args.steps)))
        return 0
    print("| scene | views | W×H | mask px | variant | CPU s/step | refresh CPU s | "
          "peak RSS MB (steps) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for scene in args.scenes:
        for var in variants:
            cmd = [
                sys.executable,
                __file__,
                scene,
                "--one",
                "--preset",
                args.preset,
                "--steps",
                str(args.steps),
                "--threads",
                str(args.threads),
                "--variant",
                var,
            ]
            out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
            r = json.loads(out.strip().splitlines()[-1])
            rss = " / ".join(f"{v:.0f} ({k})" for k, v in r["rss_mb_after"].items())
            ref = "—" if r["refresh_cpu_s"] is None else f"{r['refresh_cpu_s']:.2f}"
            print(
                f"| {scene} | {r['views']} | {r['width']}×{r['height']} | {r['mask_pixels']} | "
                f"{var or 'preset'} | {r['step_cpu_s']:.3f} | {ref} | {rss} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
