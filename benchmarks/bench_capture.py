"""Accuracy and run time of calibration, turntable poses and ingestion on synthetic
captures (``tpmvs.capture.synthetic``) against their ground truth.

Usage::

    nice python benchmarks/bench_capture.py [--seeds 0 1 2] [--views 6] [--calib 8]

Prints one Markdown table row per seed: focal-length and principal-point errors
of both cameras, stereo translation/rotation error, worst turntable board-pose
error, worst thermal camera pose error in the world frame of the written scene,
thermal mask IoU against the traced sphere, median AoLP error, and seconds for
calibrate and ingest.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from tpmvs.capture.ingest import ingest_capture
from tpmvs.capture.layout import load_capture, read_image
from tpmvs.capture.rig import calibrate_capture, save_calibration
from tpmvs.capture.synthetic import MARKERS, make_synthetic_capture
from tpmvs.capture.turntable import estimate_turntable
from tpmvs.data.io import load_scene
from tpmvs.geometry import pixel_grid, pixel_rays


def _deg(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.rad2deg(Rotation.from_matrix(A @ B.T).magnitude()))


def _sphere(cam, c, r):
    o, d = pixel_rays(pixel_grid(cam.width, cam.height), cam.K, cam.R, cam.t)
    b = (d * (o - c)).sum(-1)
    disc = b**2 - (((o - c) ** 2).sum(-1) - r**2)
    x = o + (-b - np.sqrt(np.maximum(disc, 0)))[..., None] * d
    n = ((x - c) / r) @ cam.R.T
    return disc > 0, np.arctan2(n[..., 1], n[..., 0]) % np.pi, -(n * (d @ cam.R.T)).sum(-1)


def run(seed: int, views: int, calib: int, work: Path) -> str:
    cap = work / f"capture-{seed}"
    tr = make_synthetic_capture(cap, n_views=views, n_calib=calib, n_frames=2, seed=seed)
    t0 = time.perf_counter()
    rig = calibrate_capture(load_capture(cap))
    t_cal = time.perf_counter() - t0
    save_calibration(cap / "calibration.json", rig)
    f_err = [
        100 * np.abs(np.diag(c.K)[:2] / np.diag(K)[:2] - 1).max()
        for c, K in ((rig.thermal, tr["K_thermal"]), (rig.visible, tr["K_visible"]))
    ]
    c_err = [
        np.abs(c.K[:2, 2] - K[:2, 2]).max()
        for c, K in ((rig.thermal, tr["K_thermal"]), (rig.visible, tr["K_visible"]))
    ]
    st_t = 1000 * np.linalg.norm(rig.stereo.t_s - tr["t_s"])
    st_r = _deg(rig.stereo.R_s, tr["R_s"])
    ims = [
        (str(p), read_image(p).astype(np.uint8))
        for p in (cap / f"views/{i:03d}/markers.png" for i in range(views))
    ]
    tt = estimate_turntable(ims, MARKERS, rig.visible.K, rig.visible.dist)
    tt_r = max(_deg(tt.board_R[i], tr["board_R"][i]) for i in range(views))
    tt_t = max(1000 * np.linalg.norm(tt.board_t[i] - tr["board_t"][i]) for i in range(views))
    t0 = time.perf_counter()
    ingest_capture(cap, work / f"scene-{seed}")
    t_ing = time.perf_counter() - t0
    th = load_scene(work / f"scene-{seed}").thermal
    wr, wt, iou, aolp = [], [], [], []
    for i, cam in enumerate(th.cameras):
        wr.append(_deg(cam.R, tr["R_thermal"][i]))
        wt.append(1000 * np.linalg.norm(cam.center + tr["R_thermal"][i].T @ tr["t_thermal"][i]))
        hit, phi, cos_t = _sphere(cam, tr["sphere_center"], tr["sphere_radius"])
        m = th.masks[i]
        iou.append((hit & m).sum() / (hit | m).sum())
        sel = hit & m & (0.2 * (1 - cos_t**2) > 0.05)
        s = th.stokes[i][sel]
        a = 0.5 * np.arctan2(s[:, 2], s[:, 1]) % np.pi
        aolp.append(np.rad2deg(np.median(np.abs((a - phi[sel] + np.pi / 2) % np.pi - np.pi / 2))))
    return (
        f"| {seed} | {f_err[0]:.3f} / {f_err[1]:.3f} | {c_err[0]:.2f} / {c_err[1]:.2f} | "
        f"{st_t:.2f} / {st_r:.3f} | {tt_r:.3f} / {tt_t:.2f} | {max(wr):.3f} / {max(wt):.2f} | "
        f"{min(iou):.3f} | {max(aolp):.2f} | {t_cal:.1f} / {t_ing:.1f} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--views", type=int, default=6)
    ap.add_argument("--calib", type=int, default=8)
    args = ap.parse_args()
    print(
        "| seed | focal err % th / vis | pp err px th / vis | stereo t mm / R deg | "
        "turntable R deg / t mm | thermal pose R deg / centre mm | mask IoU | AoLP med deg "
        "| calibrate / ingest s |"
    )
    print("|" + " --- |" * 9)
    with tempfile.TemporaryDirectory() as d:
        for seed in args.seeds:
            print(run(seed, args.views, args.calib, Path(d)), flush=True)


if __name__ == "__main__":
    main()
