"""Metal and rough surfaces against the smooth dielectric: one object, default preset.

    python benchmarks/bench_materials.py run OUT [--object vase] [--preset fast]
    python benchmarks/bench_materials.py table OUT

``run`` simulates the object (``tpmvs simulate`` defaults: 24 views, 320x256, 45 °C in a
23 °C room, NETD 40 mK) once per material, reconstructs each with ``tpmvs reconstruct``
and evaluates it with ``tpmvs evaluate`` (each step skipped when its output exists, so a
run can be resumed); put it under ``cpuslot``. ``table`` prints the markdown table of
``OUT``: per material the input's quality (AoLP error against the azimuth of the
ground-truth normals, DoLP) beside the reconstruction's Chamfer and normal error.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from tpmvs import polarimetry
from tpmvs.data import load_scene
from tpmvs.geometry import normal_azimuth

MATERIALS = {  # name: extra `tpmvs simulate` options
    "smooth dielectric (η 1.5)": [],
    "aluminium (η 31.3+104.1i)": ["--eta", "aluminium"],
    "rough ceramic (η 1.5, d 0.5)": ["--depolarization", "0.5"],
    "rough ceramic (η 1.5, d 0.8)": ["--depolarization", "0.8"],
}


def slug(name: str) -> str:
    return {0: "smooth", 1: "aluminium", 2: "rough05", 3: "rough08"}[list(MATERIALS).index(name)]


def tpmvs(*args: str) -> None:
    print("$ tpmvs", " ".join(args), flush=True)
    subprocess.run([sys.executable, "-m", "tpmvs", *args], check=True)


def run(out: Path, obj: str, preset: str) -> None:
    for name, extra in MATERIALS.items():
        scene, rec = out / "scenes" / slug(name), out / "runs" / slug(name)
        if not (scene / "scene.json").is_file():
            tpmvs("simulate", obj, str(scene), "--quiet", *extra)
        if not (rec / "mesh.ply").is_file():
            tpmvs("reconstruct", str(scene), str(rec), "--preset", preset, "--no-progress")
        if not (rec / "metrics.json").is_file():
            tpmvs("evaluate", str(rec), str(scene), "--no-maps")


def input_quality(scene_dir: Path) -> dict[str, float]:
    """AoLP error (degrees, mod 180°) against the true normal azimuth φ, share of pixels
    more than 45° off (the phase is wrong or noise rules), median DoLP."""
    sc = load_scene(scene_dir, modalities=("thermal",))
    th, errs, dolps = sc.thermal, [], []
    for i, cam in enumerate(th.cameras):
        n = sc.gt.thermal_normals[i]
        m = th.masks[i] & np.isfinite(n[..., 0])
        phi = normal_azimuth(n[m].astype(np.float64) @ cam.R.T)
        e = np.mod(th.aolp[i][m] - phi, np.pi)
        errs.append(np.degrees(np.minimum(e, np.pi - e)))
        dolps.append(polarimetry.dolp(th.stokes[i][m].astype(np.float64)))
    e, d = np.concatenate(errs), np.concatenate(dolps)
    return {
        "aolp_mean": float(e.mean()),
        "aolp_median": float(np.median(e)),
        "off45": float(100 * (e > 45).mean()),
        "dolp_median": float(np.median(d)),
    }


def table(out: Path) -> str:
    rows = [
        "| material | input AoLP error, mean / median ° | pixels > 45° off | DoLP median "
        "| Chamfer % of diagonal | normal MAE ° (median) | F-score @ 1 % |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name in MATERIALS:
        scene, rec = out / "scenes" / slug(name), out / "runs" / slug(name)
        if not (scene / "scene.json").is_file():
            continue
        q = input_quality(scene)
        cells = [f"{q['aolp_mean']:.1f} / {q['aolp_median']:.1f}", f"{q['off45']:.1f} %"]
        cells.append(f"{q['dolp_median']:.4f}")
        mfile = rec / "metrics.json"
        if mfile.is_file():
            m = json.loads(mfile.read_text())
            cells += [
                f"{100 * m['chamfer_rel']:.3f}",
                f"{m['normal_mae_deg']:.2f} ({m['normal_median_deg']:.2f})",
                f"{m['fscore']:.3f}",
            ]
        else:
            cells += ["(no run)"] * 3
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="simulate, reconstruct and evaluate every material")
    r.add_argument("out", type=Path)
    r.add_argument("--object", default="vase", help="built-in or mesh file (default vase)")
    r.add_argument("--preset", default="fast", help="reconstruction preset (default fast)")
    t = sub.add_parser("table", help="print the markdown table of OUT")
    t.add_argument("out", type=Path)
    a = ap.parse_args()
    if a.cmd == "run":
        run(a.out, a.object, a.preset)
    print(table(a.out))


if __name__ == "__main__":
    main()
