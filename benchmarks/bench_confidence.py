"""Does the GT-free confidence map point at the error? On a run of the shape suite.

For every object of a suite run folder (``bench_suite.py --out RUN``), computes the
confidence map of its mesh (:func:`tpmvs.recon.confidence.vertex_confidence`, what
``tpmvs reconstruct`` writes as ``confidence.ply``) from the cached scene, and the
distance of each mesh vertex to the ground truth after the run's ICP alignment
(``metrics.json``), in pixels. The table, area-weighted over the mesh:

- grey: support below one effective view; yellow: residual over 15° (supported);
- the mean error on grey + yellow against the rest, and their share of all error;
- the share of the area more than 2 px off that is grey or yellow;
- on supported vertices, the mean error where the residual is over 15° against the
  rest (does the residual alone find error?), where that is a tenth of a percent of
  the surface or more.

Example (the table of ``benchmarks/results/suite.md``, fourteenth session)::

    python benchmarks/bench_confidence.py --run /tmp/s13/r1_h1 --cache /tmp/s/cache \\
        --out /tmp/s15/confidence.md
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_suite import all_objects, capture_tag


def object_stats(run_obj: Path, scene_dir: Path, figures: Path | None = None) -> dict:
    import torch
    import trimesh

    from tpmvs.data.io import load_scene
    from tpmvs.evaluate.distances import point_to_surface
    from tpmvs.recon.confidence import _vertex_area, vertex_confidence, write_confidence
    from tpmvs.recon.methods import reliability_maps
    from tpmvs.render.views import ViewSet

    mod = load_scene(scene_dir, ("thermal",)).modality("thermal")
    views = ViewSet.from_modality(mod, torch.device("cpu"))
    weights = reliability_maps(mod, views, None).numpy()
    mesh = trimesh.load(run_obj / "mesh.ply", force="mesh", process=False)
    t = time.perf_counter()
    conf = vertex_confidence(mesh, mod.cameras, mod.masks, mod.aolp, weights)
    seconds = time.perf_counter() - t
    if figures is not None:
        (figures / run_obj.name).mkdir(parents=True, exist_ok=True)
        write_confidence(figures / run_obj.name, mesh, conf, mod.cameras)
    metrics = json.loads((run_obj / "metrics.json").read_text())
    al = metrics["alignment"]
    x = al["scale"] * np.asarray(mesh.vertices) @ np.asarray(al["R"]).T + np.asarray(al["t"])
    gt = trimesh.load(scene_dir / "gt" / "mesh.ply", force="mesh", process=False)
    err = point_to_surface(x, gt)[0] / metrics["regions"]["pixel_size"]
    a = _vertex_area(mesh)
    a = a / a.sum()
    weak = conf["support"] < 1
    off = (np.nan_to_num(conf["residual_deg"], nan=90.0) > 15) & ~weak
    flag, bad = weak | off, err > 2

    def mean(sel):
        return float((a * err)[sel].sum() / a[sel].sum()) if a[sel].sum() > 0 else float("nan")

    return {
        "grey": float(a[weak].sum()),
        "yellow": float(a[off].sum()),
        "err_flagged_px": mean(flag),
        "err_rest_px": mean(~flag),
        "error_share_flagged": float((a * err)[flag].sum() / (a * err).sum()),
        "bad_share": float(a[bad].sum()),
        "bad_flagged": float(a[flag & bad].sum() / a[bad].sum()) if a[bad].sum() > 0 else None,
        "residual_ratio": mean(off) / mean(~flag) if a[off].sum() >= 1e-3 else None,
        "confidence_s": seconds,
        "vertices": len(mesh.vertices),
    }


def table(rows: dict[str, dict]) -> str:
    head = (
        "| object | grey (support < 1) | yellow (residual > 15°) | mean error there, px | "
        "elsewhere, px | their share of the error | of the area > 2 px off (its share): "
        "grey or yellow | supported: error where residual > 15° / elsewhere |\n"
        "|---|---|---|---|---|---|---|---|\n"
    )
    out = []
    for name, r in rows.items():
        bad = "—" if r["bad_flagged"] is None else f"{r['bad_flagged']:.2f}"
        ratio = "—" if r["residual_ratio"] is None else f"{r['residual_ratio']:.1f}×"
        out.append(
            f"| {name} | {r['grey']:.3f} | {r['yellow']:.3f} | {r['err_flagged_px']:.2f} | "
            f"{r['err_rest_px']:.2f} | {r['error_share_flagged']:.2f} | {bad} "
            f"({r['bad_share']:.3f}) | {ratio} |"
        )
    return head + "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", type=Path, required=True, help="a bench_suite.py --out folder")
    p.add_argument("--cache", type=Path, required=True, help="its scene cache")
    p.add_argument("--objects", nargs="+", default=None, help="default: every object in --run")
    p.add_argument("--tag", default=capture_tag(24, [20.0]), help="the cache's capture tag")
    p.add_argument("--figures", type=Path, default=None, help="also write confidence.png here")
    p.add_argument("--out", type=Path, default=None, help="write the table (markdown) here")
    args = p.parse_args(argv)
    names = args.objects or [o for o in all_objects() if (args.run / o / "mesh.ply").exists()]
    rows = {}
    for name in names:
        rows[name] = object_stats(args.run / name, args.cache / f"{name}__{args.tag}", args.figures)
        print(name, json.dumps(rows[name]), flush=True)
    text = table(rows)
    print(text)
    if args.out is not None:
        args.out.write_text(text)
        args.out.with_suffix(".json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
