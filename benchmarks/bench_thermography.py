"""Benchmark of 3D thermography (issue 14): temperature and η error, corrected vs naive.

For each scene, the estimate on the reconstructed mesh (``RUNS/run_<name>/mesh.ply``)
and on the ground-truth mesh (separating the thermography's error from the
reconstruction's); mean |T error| over the surface and over the views at θ > 60°,
η per part, uncertainty calibration, wall time. ``--variants`` also measures the
priors, the sampling and the node size on the given scenes.

    tpmvs simulate vase /tmp/14/vase
    tpmvs simulate ../shared/data/meshes/spot.obj /tmp/14/spot
    tpmvs simulate tumbler /tmp/14/tumbler --eta 1.5 1.8
    tpmvs reconstruct /tmp/14/vase /tmp/14/run_vase          # (spot, tumbler alike)
    python benchmarks/bench_thermography.py --root /tmp/14 vase spot tumbler \\
        --out /tmp/14/bench --json /tmp/14/bench/results.json
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

from tpmvs.evaluate.thermography import evaluate_thermography
from tpmvs.thermography import ThermographyConfig, run_thermography

VARIANTS = {
    "default": {},
    "no prior": {"smooth_eta": None, "smooth_T_K": None},
    "eta prior only": {"smooth_T_K": None},
    "strong eta prior (0.003)": {"smooth_eta": 0.003},
    "vertex sampling": {"sampling": "vertex"},
    "no normal-error weights": {"normal_std_deg": 0.0},
    "no self-reflection": {"self_reflection": False},
}


def one(scene: Path, mesh: Path, out: Path, cfg: ThermographyConfig, renders: bool) -> dict:
    t = time.perf_counter()
    s = run_thermography(mesh.parent, scene, cfg, mesh_path=mesh, out_dir=out, renders=renders)
    wall = time.perf_counter() - t
    m = evaluate_thermography(out, scene, mesh_path=mesh, renders=renders)
    return {"summary": s, "metrics": m, "wall_s": wall}


def row(name: str, which: str, r: dict) -> str:
    m, s = r["metrics"], r["summary"]
    c, n = m["corrected"], m["naive"]
    parts = "; ".join(
        f"{p['eta_true']:.2f}→{p['eta_median']:.3f}" for p in m["eta_parts"]
    )  # truth → median estimate
    regions = ", ".join(f"{g['eta_weighted_mean']:.3f}" for g in s["eta_regions"])
    u = m["uncertainty"]
    return (
        f"| {name} | {which} | {c['mae_K']:.3f} | {n['mae_K']:.3f} | "
        f"{c['silhouette_mae_K']:.3f} | {n['silhouette_mae_K']:.3f} | {c['bias_K']:+.3f} | "
        f"{parts} | {regions} | {u.get('median_std_K', float('nan')):.3f} / "
        f"{100 * u.get('within_2sigma', float('nan')):.0f} % | {r['wall_s']:.1f} |"
    )


HEADER = (
    "| scene | mesh | mean abs T err corrected (K) | naive (K) | θ>60° corrected (K) | "
    "θ>60° naive (K) | bias corrected (K) | η per part: truth→median | η regions found | "
    "median σ_T (K) / within 2σ | wall s |\n"
    "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="+", help="scene names under --root")
    ap.add_argument("--root", type=Path, default=Path("/tmp/14"), help="scenes and runs live here")
    ap.add_argument("--out", type=Path, default=Path("/tmp/14/bench"), help="output folder")
    ap.add_argument("--json", type=Path, default=None, help="write all results here")
    ap.add_argument("--variants", action="store_true", help="measure the variants too")
    ap.add_argument(
        "--variants-on", nargs="*", default=None, help="scenes for the variants (default: all)"
    )
    ap.add_argument("--only", nargs="*", default=None, help="variant names to run (default: all)")
    ap.add_argument("--gt-only", action="store_true", help="only the ground-truth meshes")
    ap.add_argument("--recon-only", action="store_true", help="only the reconstructed meshes")
    args = ap.parse_args(argv)
    base = ThermographyConfig()
    results, lines = {}, [HEADER]
    for name in args.scenes:
        scene = args.root / name
        meshes = {"recon": args.root / f"run_{name}" / "mesh.ply", "GT": scene / "gt" / "mesh.ply"}
        if args.gt_only:
            meshes.pop("recon")
        if args.recon_only:
            meshes.pop("GT")
        for which, mesh in meshes.items():
            wanted = args.variants and (args.variants_on is None or name in args.variants_on)
            variants = VARIANTS if wanted and which == "recon" else {"default": {}}
            if args.only is not None:
                variants = {k: v for k, v in variants.items() if k in args.only}
            for vname, over in variants.items():
                cfg = replace(base, **over)
                out = args.out / f"{name}_{which}_{vname.replace(' ', '_')}"
                r = one(scene, mesh, out, cfg, renders=vname == "default")
                results[f"{name}/{which}/{vname}"] = r
                label = name if vname == "default" else f"{name} ({vname})"
                lines.append(row(label, which, r))
                print(lines[-1], flush=True)
    print("\n".join(lines))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
