"""Masks made from thermal images against the simulator's: the cut in s0 alone, and the
cut whose edge pixels are decided by coverage (``thermal_mask`` on the Stokes image).

For each scene: wrong pixels against the simulator's masks (pixels at least half
covered), missed and extra, summed over the views; the η fitted per view (median);
and the cost of each rule per view. Scenes are the suite's (``bench_suite.scene_for``,
cached under ``--cache``) for ``--objects``, plus any scene folders in ``--scenes``
(variants made with ``tpmvs simulate``: other η, colder objects, mosaics).

    python benchmarks/bench_masks.py --subpixels 3 --out /tmp/masks/ss3.md
    python benchmarks/bench_masks.py --subpixels 1 --out /tmp/masks/ss1.md
    tpmvs simulate sphere /tmp/v/eta2 --views 6 --subpixels 3 --eta 2.0
    python benchmarks/bench_masks.py --objects --scenes /tmp/v/eta2 --out /tmp/masks/v.md
    python benchmarks/bench_masks.py --blur 0.5 --objects spot vase --out /tmp/masks/b.md

Mixed pixels need ``--subpixels 3`` (3×3 rays per pixel, like a lens's blur); with one
ray a pixel is all object or all room and only the limb's darkening is tested.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_suite import MESHES, all_objects, scene_for, source


def measure(scene: Path, blur: float = 0.0) -> dict:
    """Wrong pixels of both rules on one scene, the fitted η and the cost per view;
    ``blur`` > 0: a Gaussian of that σ (pixels) on the Stokes images first, as a
    lens wider than the pixel would blur them (the masks to match are unchanged)."""
    from scipy import ndimage

    from tpmvs.data.io import load_scene
    from tpmvs.polarimetry import thermal_mask
    from tpmvs.polarimetry.mask import _levels, fit_emission

    th = load_scene(scene, modalities=("thermal",)).thermal
    truth = np.asarray(th.masks, bool)
    stokes = np.asarray(th.stokes, np.float64)
    if blur > 0:
        stokes = ndimage.gaussian_filter(stokes, (0, blur, blur, 0))
    s0 = stokes[..., 0]
    hot = bool(np.median(s0[truth]) > np.median(s0[~truth]))
    row = {"scene": scene.name, "views": len(truth), "pixels": int(truth.sum())}
    wrong = np.zeros((2, 2), int)
    cost = [0.0, 0.0]
    etas = []
    for i in range(len(truth)):
        t0 = time.perf_counter()
        cut = thermal_mask(s0[i], hot)
        t1 = time.perf_counter()
        edge = thermal_mask(stokes[i], hot)
        t2 = time.perf_counter()
        cost[0] += t1 - t0
        cost[1] += t2 - t1
        for k, m in enumerate((cut, edge)):
            wrong[k] += [(truth[i] & ~m).sum(), (~truth[i] & m).sum()]
        b = _levels(s0[i], hot)[0]
        interior = ndimage.binary_erosion(cut, np.ones((3, 3), bool))
        excess = (s0[i] - b) * (1 if hot else -1)
        etas.append(fit_emission(excess, np.hypot(stokes[i][..., 1], stokes[i][..., 2]), interior))
    row["cut"], row["edge"] = wrong[0].tolist(), wrong[1].tolist()
    row["eta"] = float(np.median([e for e, _ in etas]))
    row["fit_residual"] = float(np.median([r for _, r in etas]))
    row["ms_cut"], row["ms_edge"] = (1e3 * c / len(truth) for c in cost)
    return row


def table(rows: list[dict], tuned: set[str]) -> str:
    out = [
        "| scene | mask px | cut in s0: missed / extra | edge by coverage: missed / extra "
        "| ratio | η fitted (residual) | ms per view: cut, edge |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        name = r["scene"].split("__")[0] if "__" in r["scene"] else r["scene"]
        mark = " (tuned on)" if name in tuned else ""
        a, b = sum(r["cut"]), sum(r["edge"])
        out.append(
            f"| {r['scene']}{mark} | {r['pixels']} | {r['cut'][0]} / {r['cut'][1]} | "
            f"{r['edge'][0]} / {r['edge'][1]} | {a / max(b, 1):.2f} | "
            f"{r['eta']:.2f} ({r['fit_residual']:.3f}) | {r['ms_cut']:.1f}, {r['ms_edge']:.1f} |"
        )
    judged = [r for r in rows if r["scene"].split("__")[0] not in tuned]
    if judged:
        a = sum(sum(r["cut"]) for r in judged)
        b = sum(sum(r["edge"]) for r in judged)
        out.append(
            f"\nScenes not tuned on ({len(judged)}): {a} wrong pixels with the cut, {b} with "
            f"the edge by coverage ({a / max(b, 1):.2f}× fewer)."
        )
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--objects", nargs="*", default=None, help="suite objects (default: all)")
    ap.add_argument("--scenes", nargs="*", type=Path, default=[], help="other scene folders")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/tpmvs-suite-cache"))
    ap.add_argument("--meshes", type=Path, default=MESHES)
    ap.add_argument("--views", type=int, default=24)
    ap.add_argument("--subpixels", type=int, default=3)
    ap.add_argument(
        "--tuned",
        nargs="*",
        default=["spot", "grooved", "sphere"],
        help="objects the rule was tuned on (marked, left out of the total)",
    )
    ap.add_argument("--blur", type=float, default=0.0, help="Gaussian σ (px) on the images")
    ap.add_argument("--out", type=Path, required=True, help="Markdown table to write")
    args = ap.parse_args(argv)
    objects = all_objects() if args.objects is None else args.objects
    scenes = []
    for name in objects:
        src, why = source(name, args.meshes)
        if src is None:
            print(f"{name}: skipped ({why})")
            continue
        tag = (args.views, [20.0], 2.0, (320, 256), args.subpixels, 1)
        scenes.append(scene_for(name, src, args.cache, *tag))
    rows = []
    for scene in [*scenes, *args.scenes]:
        rows.append(measure(scene, args.blur))
        r = rows[-1]
        print(f"{r['scene']}: cut {r['cut']}, edge {r['edge']}, eta {r['eta']:.2f}", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".tmp")
    tmp.write_text(table(rows, set(args.tuned)))
    tmp.replace(args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
