"""Accuracy against wall time of a preset on a scene (the ``fast`` preset's benchmark).

Trains with the engine's own :class:`tpmvs.recon.trainer.Run`; at each of the
``--eval-at`` training minutes it extracts the mesh and evaluates it with
``tpmvs.evaluate.evaluate_run`` (ICP alignment, independent of training). The
clock counts training only; mesh extraction of the last point is timed
separately, so ``train + final mesh`` is the wall time a user waits.

Example (the numbers of ``benchmarks/results/fast.md``)::

    tpmvs simulate ../shared/data/meshes/spot.obj /tmp/spot
    python benchmarks/bench_fast.py /tmp/spot --preset fast --minutes 9 \\
        --eval-at 1 2 4 6 9 --out /tmp/bench/spot_fast
    python benchmarks/bench_fast.py /tmp/spot --preset fast --set tsc_weighting=none ...

Writes ``OUT/curve.json`` and prints one Markdown row per evaluation.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import torch


def apply_overrides(cfg, items: list[str]):
    """``key=value`` overrides, nested with dots (``field.grid_options.max_res=96``):
    the same parser as ``tpmvs reconstruct --set``."""
    from tpmvs.recon.config import with_overrides

    return with_overrides(cfg, items)


def evaluate_now(run, out: Path, scene, resolution: int) -> dict:
    from tpmvs.evaluate import evaluate_run
    from tpmvs.recon.mesh import extract_mesh, write_mesh

    t = time.perf_counter()
    run.field.eval()
    mesh = extract_mesh(run.field, run.modality.scale_mat, resolution)
    run.field.train()
    mesh_s = time.perf_counter() - t
    out.mkdir(parents=True, exist_ok=True)
    write_mesh(mesh, out / "mesh.ply")
    m = evaluate_run(out, scene, error_maps=False, progress=False)
    keys = ("chamfer_rel", "normal_mae_deg", "chamfer", "fscore")
    return {"mesh_s": mesh_s, **{k: m.get(k) for k in keys}}


def reliability_calibration(scene_dir: str) -> None:
    """Print predicted reliability against the measured ``E[cos 2(AoLP − φ_gt)]``.

    ``φ_gt`` is the azimuth of the scene's ground-truth normals; the weight of
    ``tpmvs.recon.reliability`` predicts exactly this expectation.
    """
    import numpy as np

    from tpmvs.data.io import load_scene
    from tpmvs.recon import reliability as rel

    m = load_scene(scene_dir, modalities=("thermal",))
    sc, m = m, m.thermal
    sigma_i = rel.estimate_image_noise(m.images, m.angles_rad, m.masks)
    sigma_s = rel.stokes_noise_std(sigma_i, m.angles_rad)[1]
    w = rel.aolp_reliability(torch.as_tensor(m.stokes), sigma_s).numpy()
    n_cam = np.einsum("vij,vhwj->vhwi", m.R, sc.gt.thermal_normals)
    phi = np.arctan2(n_cam[..., 1], n_cam[..., 0])
    c = np.cos(2 * (m.aolp - phi))
    ok = m.masks & np.isfinite(c)
    print(
        f"{scene_dir}: sigma_I {sigma_i:.4g}, sigma_s {sigma_s:.4g}, "
        f"median AoLP error {np.degrees(np.median(np.arccos(c[ok].clip(-1, 1)) / 2)):.2f} deg"
    )
    print("| weight bin | share of pixels | mean weight | measured E[cos 2Δ] |\n|---|---|---|---|")
    for lo, hi in [(0, 0.2), (0.2, 0.5), (0.5, 0.8), (0.8, 1.01)]:
        s = ok & (w >= lo) & (w < hi)
        print(
            f"| [{lo}, {min(hi, 1)}] | {s.sum() / ok.sum():.3f} | {w[s].mean():.3f} | "
            f"{c[s].mean():.3f} |"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--minutes", type=float, default=9.0, help="training wall minutes")
    ap.add_argument("--eval-at", type=float, nargs="+", default=[1, 2, 4, 6, 9])
    ap.add_argument(
        "--set", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
        help="config overrides; repeatable, several per flag (--set a=1 b=2 --set c=3)",
    )  # fmt: skip
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument(
        "--clock",
        choices=("cpu", "wall"),
        default="wall",
        help="what --minutes and --eval-at count: wall time, or process CPU "
        "time / threads (the wall time of an otherwise idle machine)",
    )
    ap.add_argument("--out")
    ap.add_argument("--label", default=None)
    ap.add_argument(
        "--calibrate",
        action="store_true",
        help="only print the reliability calibration of the scene",
    )
    args = ap.parse_args(argv)
    if args.calibrate:
        reliability_calibration(args.scene)
        return 0

    from tpmvs.data.io import load_scene
    from tpmvs.errors import InputError
    from tpmvs.recon.config import preset
    from tpmvs.recon.trainer import Run

    torch.set_num_threads(args.threads)
    out = Path(args.out)
    scene = load_scene(args.scene, modalities=("thermal",))
    cfg = apply_overrides(preset(args.preset), args.set)
    cfg.progress = False
    dev = torch.device("cuda" if cfg.device == "auto" and torch.cuda.is_available() else "cpu")
    run = Run(scene, cfg, dev)
    marks = sorted(m for m in args.eval_at if m <= args.minutes)
    if not marks or marks[-1] < args.minutes:
        marks.append(args.minutes)
    label = args.label or f"{args.preset} {' '.join(args.set)}".strip()
    curve, train_s, wall_s, rollbacks = [], 0.0, 0.0, 0
    print(f"| {label} | min ({args.clock}) | wall min | steps | chamfer_rel % | normal MAE ° "
          "| mesh s |", flush=True)  # fmt: skip
    while marks:
        t, c = time.perf_counter(), time.process_time()
        logs = run.train_step()
        if dev.type == "cuda":
            torch.cuda.synchronize()
        wall_s += time.perf_counter() - t
        cpu = (time.process_time() - c) / args.threads
        train_s += cpu if args.clock == "cpu" else time.perf_counter() - t
        if logs is None:
            rollbacks += 1
        if run.step >= run.total_steps or train_s >= 60 * marks[0]:
            try:
                m = evaluate_now(run, out / f"t{len(curve):02d}", scene, cfg.mesh_resolution)
            except InputError as e:  # a diverged field may have no zero level set
                m = {"mesh_s": float("nan"), "chamfer_rel": float("nan"),
                     "normal_mae_deg": float("nan"), "error": str(e)}  # fmt: skip
            m.update(minutes=train_s / 60, wall_minutes=wall_s / 60, steps=run.step)
            curve.append(m)
            print(f"| {label} | {m['minutes']:.2f} | {m['wall_minutes']:.2f} | {run.step} | "
                  f"{100 * m['chamfer_rel']:.3f} | {m['normal_mae_deg']:.2f} | {m['mesh_s']:.1f} |"
                  + (f" no surface: {m['error']}" if "error" in m else ""), flush=True)  # fmt: skip
            marks.pop(0)
            if run.step >= run.total_steps:
                break
    peak = _peak_rss_mb()
    record = {"scene": str(args.scene), "preset": args.preset, "overrides": args.set,
              "label": label, "curve": curve, "rollbacks": rollbacks, "peak_rss_mb": peak,
              "machine": platform.processor() or platform.machine(), "threads": args.threads,
              "device": str(dev), "clock": args.clock,
              "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
              "config": cfg.to_dict()}  # fmt: skip
    if dev.type == "cuda":
        record["gpu"] = torch.cuda.get_device_name(0)
    tmp = out / "curve.json.tmp"
    tmp.write_text(json.dumps(record, indent=1, default=str))
    os.replace(tmp, out / "curve.json")
    return 0


def _peak_rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


if __name__ == "__main__":
    sys.exit(main())
