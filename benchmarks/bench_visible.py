"""Seconds to render the visible polarisation views of a turntable with Mitsuba 3.

Usage::

    nice python benchmarks/bench_visible.py [--mesh ../shared/data/meshes/bunny.obj]
        [--views 24] [--spp 8] [--material plastic]

The object is placed as ``tpmvs simulate`` places it (0.15 m diagonal, z up), the
thermal turntable is the simulator's default (FLIR Boson 320, 24 views) and the
visible cameras are the default BFS-U3-51S5P rig (612 × 512, 5 cm baseline).
Prints one Markdown table row: mesh, views, size, spp, material, wall seconds,
CPU seconds (all threads of this process; the machine may be shared), s/view,
and the AoLP noise (circular std over the object of the difference between two
renders with different seeds, divided by √2: the per-image noise at this spp).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np

from tpmvs.polarimetry import aolp, dolp
from tpmvs.simulate import load_object
from tpmvs.simulate.config import SimConfig
from tpmvs.simulate.scene import thermal_cameras
from tpmvs.simulate.visible import render_visible, visible_cameras

DEFAULT_MESH = Path(__file__).resolve().parents[2] / "shared" / "data" / "meshes" / "bunny.obj"


def aolp_noise_deg(s_a: np.ndarray, s_b: np.ndarray, mask: np.ndarray) -> float:
    """Per-image AoLP noise (degrees) from two independent renders, where DoLP > 0.02."""
    keep = mask & (dolp(s_a) > 0.02) & (dolp(s_b) > 0.02)
    diff = 2.0 * (aolp(s_a[keep]) - aolp(s_b[keep]))  # doubled: AoLP lives mod π
    r = np.hypot(np.cos(diff).mean(), np.sin(diff).mean())
    return float(np.degrees(np.sqrt(-2.0 * np.log(r)) / 2.0 / np.sqrt(2.0)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mesh", default=str(DEFAULT_MESH))
    p.add_argument("--views", type=int, default=24)
    p.add_argument("--spp", type=int, default=8)
    p.add_argument("--material", default="plastic")
    args = p.parse_args()

    mesh = load_object(args.mesh)
    config = SimConfig(n_views=args.views)
    cams = visible_cameras(thermal_cameras(mesh, config))
    t0, c0 = time.perf_counter(), time.process_time()
    out = render_visible(mesh, cams, args.material, spp=args.spp, seed=0)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    # Noise estimate from a second render of the first view only.
    again = render_visible(mesh, cams[:1], args.material, spp=args.spp, seed=1000, progress=False)
    noise = aolp_noise_deg(out["stokes"][0], again["stokes"][0], out["masks"][0])
    c = cams[0]
    print(f"# {platform.processor() or platform.machine()}, {time.strftime('%Y-%m-%d')}")
    print(f"# load average at the end: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print("| mesh | views | size | spp | material | seconds | CPU s | s/view | AoLP noise (deg) |")
    print(
        f"| {Path(args.mesh).name} | {len(cams)} | {c.width}x{c.height} | {args.spp} "
        f"| {args.material} | {seconds:.1f} | {cpu:.1f} | {seconds / len(cams):.2f} | {noise:.1f} |"
    )


if __name__ == "__main__":
    main()
