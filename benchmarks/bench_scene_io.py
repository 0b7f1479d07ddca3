"""Seconds to write, load and validate a scene folder of the default thermal size.

Usage::

    nice python benchmarks/bench_scene_io.py [--views 24] [--width 320] [--height 256]
        [--encoding float32|counts14] [--repeat 3]

The scene is synthetic (random physical polarizer images, 4 angles, a turntable),
so the timing is that of the file I/O and the checks alone. Prints one Markdown
table row: views, size, encoding, MiB on disk, and the best of ``--repeat`` runs
of write_scene, load_scene and validate_scene in seconds.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from tpmvs.data import Modality, Scene, load_scene, validate_scene, write_scene
from tpmvs.geometry import bounding_sphere_scale_mat, turntable_cameras


def synthetic_scene(n: int, w: int, h: int, encoding: str) -> Scene:
    rng = np.random.default_rng(0)
    K = np.array([[1250.0, 0.0, (w - 1) / 2], [0.0, 1250.0, (h - 1) / 2], [0.0, 0.0, 1.0]])
    cams = turntable_cameras(n, 0.6, 20.0, K, w, h)
    angles = np.deg2rad([0.0, 45.0, 90.0, 135.0])
    s0, rho, phi = (rng.uniform(a, b, (n, h, w, 1)) for a, b in ((40, 60), (0, 0.2), (0, 7)))
    images = (0.5 * s0 * (1 + rho * np.cos(2 * angles - 2 * phi))).astype(np.float32)
    masks = np.zeros((n, h, w), bool)
    masks[:, h // 4 : 3 * h // 4, w // 4 : 3 * w // 4] = True
    meta = {}
    if encoding == "counts14":
        meta["encoding"] = {"file": "tiff", "dtype": "uint16", "gain": 80 / 16383, "bits": 14}
    scale_mat = bounding_sphere_scale_mat(np.array([[-0.08] * 3, [0.08] * 3]))
    m = Modality("thermal", cams, scale_mat, masks, images=images, angles_rad=angles, meta=meta)
    return Scene(Path("."), {"units": "m"}, m)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=24)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=256)
    ap.add_argument("--encoding", choices=("float32", "counts14"), default="float32")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    scene = synthetic_scene(a.views, a.width, a.height, a.encoding)
    best = {"write": np.inf, "load": np.inf, "validate": np.inf}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "scene"
        for _ in range(a.repeat):
            for name, fn in (
                ("write", lambda: write_scene(root, scene)),
                ("load", lambda: load_scene(root)),
                ("validate", lambda: validate_scene(root)),
            ):
                t = time.perf_counter()
                fn()
                best[name] = min(best[name], time.perf_counter() - t)
        mib = sum(p.stat().st_size for p in root.rglob("*") if p.is_file()) / 2**20
    print("| views | size | encoding | MiB | write s | load s | validate s |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    print(
        f"| {a.views} | {a.width}x{a.height} | {a.encoding} | {mib:.1f} | "
        f"{best['write']:.2f} | {best['load']:.2f} | {best['validate']:.2f} |"
    )


if __name__ == "__main__":
    main()
