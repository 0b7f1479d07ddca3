"""Emission against reflection (``TrainConfig.phase``): the benchmarks of
``benchmarks/results/phase.md``.

* ``decide SCENE...``: for each phase rule, the share of the object's pixels
  (reliability-weighted) whose AoLP, after the rule's π/2 turn, agrees with the
  azimuth of the ground-truth normal (within 45°); plus the phase report (the
  near-zero-contrast warning). No training; reads ``gt/`` (the benchmark may, the
  reconstruction does not).
* ``speed SCENE``: seconds per training step of ``fast`` with ``phase=emission``
  and with another phase, interleaved in one process (the ratio under one load).
* ``table RUN...``: one Markdown row per ``tpmvs reconstruct`` run folder that
  ``tpmvs evaluate`` has scored (Chamfer % of the diagonal, normal MAE, wall time
  from ``OUT/history.json``, warnings, NaN check of the mesh).

Example::

    python benchmarks/bench_phase.py decide /tmp/11r/sc/spot10 /tmp/11r/sc/spot45_neigh
    python benchmarks/bench_phase.py speed /tmp/11r/sc/spot45 --steps 30
    python benchmarks/bench_phase.py table /tmp/11r/runs/*
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch


def gt_azimuth(scene) -> np.ndarray:
    """``(V, H, W)`` azimuth of the ground-truth normal in each camera frame."""
    m = scene.thermal
    n_cam = np.einsum("vij,vhwj->vhwi", m.R, scene.gt.thermal_normals)
    return np.arctan2(n_cam[..., 1], n_cam[..., 0])


def agreement(aolp: np.ndarray, phi: np.ndarray, ok: np.ndarray, w: np.ndarray) -> float:
    """Weighted share of pixels ``ok`` where the axis ``aolp`` is within 45° of ``phi``."""
    good = np.cos(2 * (aolp - phi)) > 0
    return float((w[ok] * good[ok]).sum() / max(w[ok].sum(), 1e-12))


TILT_DEG = 10.0


def latent_aolp(scene, ok: np.ndarray, seed: int = 0) -> np.ndarray:
    """AoLP after the ``latent`` choice (prior: ``pixel``) with the ground-truth normal
    tilted by ``TILT_DEG`` in a random direction, as a current estimate would be."""
    from tpmvs.recon import phase as ph

    m = scene.thermal
    prior = ph.flip_aolp(m.aolp, ph.phase_signs(m.stokes, m.masks, "pixel"))
    out = prior.copy()
    g = torch.Generator().manual_seed(seed)
    R = torch.as_tensor(m.R, dtype=torch.float64)
    for i in range(m.n_views):
        n = torch.as_tensor(scene.gt.thermal_normals[i][ok[i]], dtype=torch.float64)
        side = torch.randn(n.shape, generator=g, dtype=n.dtype)
        side = torch.nn.functional.normalize(torch.cross(side, n, dim=1), dim=1)
        t = np.radians(TILT_DEG)
        n_est = n * np.cos(t) + side * np.sin(t)
        a = torch.as_tensor(prior[i][ok[i]], dtype=n.dtype)[:, None]
        flip = ph.latent_choice(n_est, a, R[i : i + 1])[:, 0].numpy()
        out[i][ok[i]] = ph.flip_aolp(prior[i][ok[i]], np.where(flip, -1, 1))
    return out


def decide(paths: list[str]) -> None:
    from tpmvs.data.io import load_scene
    from tpmvs.recon import phase as ph
    from tpmvs.recon import reliability as rel

    modes = ("emission", "scene", "pixel")
    cols = (*modes, f"latent (normal off by {TILT_DEG:.0f}°)")
    print("| scene | " + " | ".join(cols) + " | informative share | contrast (σ) | warning |")
    print("|---" * (len(cols) + 4) + "|")
    for path in paths:
        scene = load_scene(path, modalities=("thermal",))
        m = scene.thermal
        sigma_i = rel.estimate_image_noise(m.images, m.angles_rad, m.masks)
        s0n, s12n = rel.stokes_noise_std(sigma_i, m.angles_rad)
        w = rel.aolp_reliability(torch.as_tensor(m.stokes), s12n).numpy()
        phi = gt_azimuth(scene)
        ok = m.masks & np.isfinite(phi)
        cells = []
        for mode in modes:
            t = time.perf_counter()
            signs = ph.phase_signs(m.stokes, m.masks, mode)
            dt = time.perf_counter() - t
            cells.append(f"{100 * agreement(ph.flip_aolp(m.aolp, signs), phi, ok, w):.1f} %")
        cells.append(f"{100 * agreement(latent_aolp(scene, ok), phi, ok, w):.1f} %")
        rep = ph.phase_report(m.stokes, m.masks, w, s0n)
        warn = "**yes**" if rep["warning"] else "no"
        print(
            f"| {Path(path).name} | " + " | ".join(cells) + f" | {rep['informative_share']:.2f} "
            f"| {rep['contrast_sigma']:.0f} | {warn} |"
        )
    print(f"\n(rule time on the last scene: {1e3 * dt:.0f} ms)")


def speed(path: str, steps: int, other: str, rounds: int) -> None:
    from tpmvs.data.io import load_scene
    from tpmvs.recon.config import preset
    from tpmvs.recon.trainer import Run

    scene = load_scene(path, modalities=("thermal",))
    runs = {}
    for mode in ("emission", other):
        cfg = preset("fast").replace(phase=mode, phase_latent_start=0.0, progress=False)
        runs[mode] = Run(scene, cfg, torch.device("cpu"))
    times = {k: [] for k in runs}
    for _ in range(rounds):
        for mode, run in runs.items():
            t = time.perf_counter()
            for _ in range(steps):
                run.train_step()
            times[mode].append((time.perf_counter() - t) / steps)
    best = {k: min(v) for k, v in times.items()}
    print(
        f"{Path(path).name}: s/step best of {rounds} rounds of {steps}: "
        + ", ".join(f"{k} {v:.3f}" for k, v in best.items())
        + f"; ratio {other}/emission {best[other] / best['emission']:.3f}"
    )


def table(paths: list[str]) -> None:
    print("| run | phase | weighting | Chamfer (% diag.) | normal MAE (°) | train (s) | warning |")
    print("|---|---|---|---|---|---|---|")
    for path in paths:
        out = Path(path)
        try:
            cfg = json.loads((out / "config.json").read_text())
            met = json.loads((out / "metrics.json").read_text())
            hist = json.loads((out / "history.json").read_text())
        except (OSError, ValueError):
            print(f"| {out.name} | (not finished) | | | | | |")
            continue
        rep = cfg.get("phase_report") or {}
        warn = "; ".join(
            "near-zero contrast" if k == "warning" else "cold + emission"
            for k in ("warning", "cold_warning")
            if rep.get(k)
        )
        finite = all(np.isfinite(v) for h in hist for v in h.values() if isinstance(v, float))
        print(
            f"| {out.name} | {cfg.get('phase', 'emission')} | {cfg['tsc_weighting']} "
            f"| {100 * met['chamfer_rel']:.3f} | {met['normal_mae_deg']:.2f} "
            f"| {hist[-1]['train_s']:.0f} | {warn or '—'}{'' if finite else ' NaN!'} |"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("decide", help="per-pixel phase rules against the GT normals")
    p.add_argument("scenes", nargs="+")
    p = sub.add_parser("speed", help="s/step of phase=emission and another phase")
    p.add_argument("scene")
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--phase", default="latent")
    p = sub.add_parser("table", help="Markdown rows of scored run folders")
    p.add_argument("runs", nargs="+")
    a = ap.parse_args(argv)
    if a.cmd == "decide":
        decide(a.scenes)
    elif a.cmd == "speed":
        speed(a.scene, a.steps, a.phase, a.rounds)
    else:
        table(a.runs)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
