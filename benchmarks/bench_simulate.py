"""Seconds to simulate 24 thermal views at 320×256 of the Stanford bunny.

    python benchmarks/bench_simulate.py [--mesh PATH] [--repeat 3] [--write]

Renders with the default SimConfig (FLIR Boson 320, NETD noise, self-reflection)
and prints the best of ``--repeat`` runs, split into ray casting + shading and
(with ``--write``) writing the scene folder. Target: < 20 s on a 2-core CPU.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from tpmvs.simulate import SimConfig, load_object, simulate_scene, thermal_cameras
from tpmvs.simulate.scene import render_thermal

BUNNY = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "meshes" / "bunny.obj"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", default=str(BUNNY), help="mesh file (y-up OBJ)")
    ap.add_argument("--views", type=int, default=24, help="turntable views")
    ap.add_argument("--repeat", type=int, default=3, help="runs; the best is reported")
    ap.add_argument("--write", action="store_true", help="also time writing the scene folder")
    args = ap.parse_args()

    t0 = time.perf_counter()
    mesh = load_object(args.mesh, size_m=0.15)
    t_load = time.perf_counter() - t0
    config = SimConfig(n_views=args.views)
    cams = thermal_cameras(mesh, config)
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        out = render_thermal(mesh, cams, config, progress=False)
        times.append(time.perf_counter() - t0)
    px = int(out["masks"].sum())
    print(f"mesh: {args.mesh} ({len(mesh.faces)} faces), load {t_load:.2f} s")
    print(
        f"render {args.views} views {config.sensor.width}x{config.sensor.height}: "
        f"best {min(times):.2f} s, all {np.round(times, 2).tolist()}, "
        f"{px / args.views:.0f} object px/view"
    )
    if args.write:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            simulate_scene(mesh, Path(tmp) / "scene", config, progress=False)
            print(f"simulate_scene incl. writing: {time.perf_counter() - t0:.2f} s")


if __name__ == "__main__":
    main()
