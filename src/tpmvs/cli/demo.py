"""``tpmvs demo``: the whole pipeline on a built-in object, on a laptop CPU.

simulate (thermal turntable capture with ground truth) → reconstruct (``fast``
preset by default) → evaluate (ICP, Chamfer, normal error) → report.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

DESCRIPTION = """\
Simulate a thermal polarimetric turntable capture of a built-in object (24 views
of a FLIR Boson 320, object at 45 °C in a 23 °C room, η = 1.5, NETD 40 mK),
reconstruct it with the given preset, evaluate the mesh against the ground
truth and write OUT/report.html and OUT/report.png.

Layout of OUT: scene/ (the simulated tpmvs-scene/1 folder), run/ (mesh.ply,
config.json, checkpoints/, normals/, metrics.json, eval/), report.html.
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="simulate, reconstruct and evaluate a built-in object (minutes on a CPU)",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", type=Path, default=Path("tpmvs-demo"), help="output folder")
    p.add_argument(
        "--object",
        default="vase",
        help="built-in object (sphere, vase, bottle, tumbler) or a mesh file (default: vase)",
    )
    p.add_argument("--preset", default="fast", help="reconstruction preset (default: fast)")
    p.add_argument("--views", type=int, default=24, help="number of turntable views")
    p.add_argument("--size", type=float, default=0.15, help="object diagonal, metres")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulation and training")
    p.add_argument("--device", default="auto", help="auto, cpu or cuda (default: auto)")
    p.add_argument(
        "--max-minutes", type=float, default=None, help="cap on training wall time, minutes"
    )
    p.add_argument(
        "--reuse-scene",
        action="store_true",
        help="reuse OUT/scene if it is already there instead of simulating again",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tpmvs._lock import folder_lock

    with folder_lock(args.out):  # a second demo into the same folder is refused
        return _demo(args)


def _demo(args: argparse.Namespace) -> int:
    from tpmvs.data.io import load_scene
    from tpmvs.evaluate import evaluate_run
    from tpmvs.evaluate.summary import write_report
    from tpmvs.recon.config import preset
    from tpmvs.recon.trainer import reconstruct
    from tpmvs.simulate import SimConfig, load_object, simulate_scene

    out: Path = args.out
    scene_dir, run_dir = out / "scene", out / "run"
    progress = not args.quiet
    times: dict[str, str] = {}
    t0 = time.perf_counter()
    if args.reuse_scene and (scene_dir / "scene.json").exists():
        print(f"[1/4] reusing the scene in {scene_dir}")
    else:
        print(f"[1/4] simulating {args.views} thermal views of {args.object!r} -> {scene_dir}")
        mesh = load_object(args.object, size_m=args.size)
        simulate_scene(mesh, scene_dir, SimConfig(n_views=args.views, seed=args.seed), progress)
    times["simulate"] = f"{time.perf_counter() - t0:.1f} s"
    scene = load_scene(scene_dir)

    t1 = time.perf_counter()
    cfg = preset(args.preset).replace(seed=args.seed, device=args.device, progress=progress)
    if args.max_minutes is not None:
        cfg = cfg.replace(max_minutes=args.max_minutes)
    print(f"[2/4] reconstructing with the {args.preset!r} preset -> {run_dir}")
    result = reconstruct(scene, run_dir, cfg)
    times["reconstruct"] = f"{time.perf_counter() - t1:.1f} s ({result.steps} steps)"

    t2 = time.perf_counter()
    print("[3/4] evaluating against the ground truth")
    metrics = evaluate_run(run_dir, scene, progress=progress)
    times["evaluate"] = f"{time.perf_counter() - t2:.1f} s"

    thermo = _thermography(run_dir, scene_dir, times)

    print("[4/4] writing the report")
    times["total"] = f"{time.perf_counter() - t0:.1f} s"
    report = write_report(scene, run_dir, metrics, out_dir=out,
                          extra={f"time: {k}": v for k, v in times.items()},
                          thermography=thermo)  # fmt: skip
    print(
        f"\nChamfer {metrics['chamfer']:.3g} {metrics.get('units', 'm')} "
        f"({100 * metrics['chamfer_rel']:.3f} % of the bbox diagonal), "
        f"mean normal error {metrics['normal_mae_deg']:.2f}°, "
        f"F-score {metrics.get('fscore', float('nan')):.3f}; total {times['total']}"
    )
    if thermo is not None and thermo.get("metrics"):
        c, n = thermo["metrics"]["corrected"], thermo["metrics"]["naive"]
        print(f"thermography: mean |T error| {c['mae_K']:.2f} K ({n['mae_K']:.2f} K for a 2D "
              f"camera's constant emissivity; {c['silhouette_mae_K']:.2f} K vs "
              f"{n['silhouette_mae_K']:.2f} K at theta > 60 deg)")  # fmt: skip
    if result.confidence is not None:
        from tpmvs.recon.confidence import summary_line

        print(summary_line(result.confidence, run_dir / "confidence.png"))
    print(f"mesh: {run_dir / 'mesh.ply'}\nreport: {report}")
    return 0


def _thermography(run_dir: Path, scene_dir: Path, times: dict[str, str]) -> dict | None:
    """Temperature and η on the reconstructed mesh (run/thermography/) and their error
    against the simulated truth; None (with a message) if it fails."""
    from tpmvs.errors import TpmvsError
    from tpmvs.evaluate.thermography import evaluate_thermography
    from tpmvs.thermography import run_thermography

    t = time.perf_counter()
    print("      + 3D thermography: temperature and refractive index on the mesh")
    try:
        summary = run_thermography(run_dir, scene_dir)
        metrics = evaluate_thermography(run_dir / "thermography", scene_dir)
    except TpmvsError as e:
        print(f"      thermography skipped: {e}")
        return None
    times["thermography"] = f"{time.perf_counter() - t:.1f} s"
    return {"summary": summary, "metrics": metrics, "dir": run_dir / "thermography"}
