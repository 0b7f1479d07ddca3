"""Reconstruction benchmark: accuracy against wall time for the ``small`` and ``paper``
presets on simulated 24-view 320×256 scenes (spot.obj and the built-in vase; object
45 °C, room 23 °C, η 1.5, NETD 40 mK).

Meshes are snapshotted during training (outside the timed clock) and scored
afterwards by ``tpmvs.evaluate.evaluate_run``, which shares no code with the
trainer. Writes ``OUT/results.json`` and a Markdown table ``OUT/recon.md``.

    python benchmarks/bench_recon.py --out /tmp/bench_recon \\
        --objects vase spot --presets small paper --paper-minutes 20 --threads 1
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

SPOT = Path(__file__).resolve().parents[2] / "shared" / "data" / "meshes" / "spot.obj"


def scene_for(name: str, root: Path) -> Path:
    """Simulate (once) the scene of ``name`` under ``root``."""
    from tpmvs.simulate import SimConfig, load_object, simulate_scene

    folder = root / "scenes" / name
    if not (folder / "scene.json").is_file():
        src = str(SPOT) if name == "spot" else name
        cfg = SimConfig(n_views=24, t_object_K=318.15, t_env_K=296.15, eta=1.5, netd_K=0.04)
        simulate_scene(load_object(src), folder, cfg, progress=False, object_name=src)
    return folder


def run_one(
    scene_dir: Path,
    preset_name: str,
    out: Path,
    minutes: float | None,
    snapshots: int,
    threads: int | None,
    mesh_res: int,
    final_res: int | None = None,
) -> dict:
    """Train one preset with mesh snapshots; return the curve of metrics."""
    from tpmvs.data import load_scene
    from tpmvs.errors import InputError
    from tpmvs.evaluate import evaluate_run
    from tpmvs.recon import preset, reconstruct
    from tpmvs.recon.mesh import extract_mesh, write_mesh
    from tpmvs.recon.trainer import planned_steps

    scene = load_scene(scene_dir, modalities=("thermal",))
    cfg = preset(preset_name).replace(max_minutes=minutes, cpu_threads=threads, progress=False)
    if final_res is not None:  # the paper's 512³ marching cubes takes hours on a CPU
        cfg = cfg.replace(mesh_resolution=final_res, normal_maps=False)
    steps_total = planned_steps(scene, cfg)
    marks = {max(1, round(steps_total * (i + 1) / snapshots)) for i in range(snapshots)}
    last_t = [0.0]
    times: dict[int, float] = {}

    def snap(step: int, train_s: float, field) -> None:
        due = step in marks or (minutes and train_s - last_t[0] > 60 * minutes / snapshots)
        if due:
            last_t[0] = train_s
            d = out / f"snap_{step:06d}"
            try:
                mesh = extract_mesh(field, scene.thermal.scale_mat, mesh_res)
            except InputError as e:  # an early, diverged field may have no surface yet
                print(f"step {step}: no mesh ({e})")
                return
            write_mesh(mesh, d / "mesh.ply")
            times[step] = train_s

    cfg = cfg.replace(log_every=min(cfg.log_every, max(1, steps_total // (4 * snapshots))))
    t0 = time.monotonic()
    res = reconstruct(scene, out, cfg, callback=snap)
    wall = time.monotonic() - t0
    curve = []
    for step, t in sorted(times.items()):
        m = evaluate_run(out / f"snap_{step:06d}", scene_dir, error_maps=False, progress=False)
        curve.append({"step": step, "train_s": t, **_pick(m)})
    final = _pick(evaluate_run(out, scene_dir, progress=False))
    return {
        "preset": preset_name,
        "steps": res.steps,
        "steps_planned": steps_total,
        "train_s": res.train_s,
        "wall_s": wall,
        "final": final,
        "curve": curve,
    }


def _pick(m: dict) -> dict:
    return {k: m[k] for k in ("chamfer_rel", "normal_mae_deg") if k in m}


def table(results: list[dict], args) -> str:
    now = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "# Reconstruction benchmark (`benchmarks/bench_recon.py`)",
        "",
        f"Command: `python benchmarks/bench_recon.py {' '.join(args)}`  ",
        f"Machine: 2-core CPU dev box, no GPU ({platform.processor() or platform.machine()}), "
        f"shared with other jobs; date {now}.  ",
        "Scenes: simulated, 24 views 320×256, object 45 °C, room 23 °C, η 1.5, NETD 40 mK.  ",
        "Metrics: `tpmvs.evaluate` (ICP-aligned Chamfer / GT bbox diagonal; mean normal "
        "error in degrees), independent of the training code.",
        "",
        "| object | preset | steps (planned) | train s | Chamfer/diag | normal MAE ° |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in results:
        f = r["final"]
        lines.append(
            f"| {r['object']} | {r['preset']} | {r['steps']} ({r['steps_planned']}) | "
            f"{r['train_s']:.0f} | {f.get('chamfer_rel', float('nan')):.5f} | "
            f"{f.get('normal_mae_deg', float('nan')):.2f} |"
        )
    lines += ["", "Curves (accuracy against training wall time):", ""]
    for r in results:
        pts = ", ".join(
            f"{c['train_s']:.0f} s: {c['chamfer_rel']:.4f} / {c['normal_mae_deg']:.1f}°"
            for c in r["curve"]
        )
        lines.append(f"- {r['object']} {r['preset']}: {pts}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("bench_recon_out"))
    p.add_argument("--objects", nargs="+", default=["vase", "spot"])
    p.add_argument("--presets", nargs="+", default=["small", "paper"])
    p.add_argument("--small-minutes", type=float, default=None, help="wall cap of small")
    p.add_argument("--paper-minutes", type=float, default=20.0, help="wall cap of paper")
    p.add_argument("--snapshots", type=int, default=4)
    p.add_argument("--snapshot-resolution", type=int, default=128)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument(
        "--paper-mesh-resolution",
        type=int,
        default=192,
        help="final marching-cubes grid of paper (0: the preset's 512)",
    )
    args = p.parse_args(argv)
    cmd = list(argv) if argv is not None else sys.argv[1:]
    results = []
    for obj in args.objects:
        if obj == "spot" and not SPOT.is_file():
            print(f"skip spot: {SPOT} is absent")
            continue
        scene_dir = scene_for(obj, args.out)
        for pre in args.presets:
            cap = args.paper_minutes if pre == "paper" else args.small_minutes
            r = run_one(
                scene_dir,
                pre,
                args.out / f"{obj}_{pre}",
                cap,
                args.snapshots,
                args.threads,
                args.snapshot_resolution,
                (args.paper_mesh_resolution or None) if pre == "paper" else None,
            )
            r["object"] = obj
            results.append(r)
            print(json.dumps(r))
            (args.out / "results.json").write_text(json.dumps(results, indent=2))
            (args.out / "recon.md").write_text(table(results, cmd))
    print(table(results, cmd))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
