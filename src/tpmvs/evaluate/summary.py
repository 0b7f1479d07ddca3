"""A one-page report of a reconstruction: what went in, what came out, how good.

``write_report(scene, run_dir, metrics)`` writes ``report.png`` (a figure with, for
a few views, the thermal image, the input AoLP, the DoLP, the recovered normal
map, the ground-truth normal map and the angular error map, plus a shaded render
of the mesh) and ``report.html`` (that figure, the metrics table and links).
"""

from __future__ import annotations

import html
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from tpmvs._atomic import atomic_write_text
from tpmvs.data.types import Scene
from tpmvs.evaluate.normals import render_normal_map
from tpmvs.evaluate.report import save_figure
from tpmvs.polarimetry.colormap import normals_to_rgb, shade_normals


def pick_views(n_views: int, k: int = 3) -> list[int]:
    """``k`` views spread evenly over the turntable (all of them if fewer)."""
    if n_views <= k:
        return list(range(n_views))
    return [round(i * n_views / k) % n_views for i in range(k)]


def _load_pred_normals(run_dir: Path, i: int) -> np.ndarray | None:
    p = run_dir / "normals" / f"{i:03d}.npy"
    return np.load(p, allow_pickle=False) if p.exists() else None


def _metric_rows(metrics: dict[str, Any]) -> list[tuple[str, str]]:
    def fmt(key: str, scale: float = 1.0, unit: str = "", digits: int = 4) -> str:
        v = metrics.get(key)
        return "—" if v is None else f"{float(v) * scale:.{digits}g}{unit}"

    units = metrics.get("units", "m")
    return [
        ("Chamfer distance", fmt("chamfer", unit=f" {units}")),
        ("Chamfer / bbox diagonal", fmt("chamfer_rel", 100.0, " %", 3)),
        ("mean normal error", fmt("normal_mae_deg", unit="°", digits=3)),
        ("median normal error", fmt("normal_median_deg", unit="°", digits=3)),
        ("F-score", fmt("fscore", digits=3)),
        ("normal-map coverage", fmt("coverage", 100.0, " %", 3)),
        ("alignment", str(metrics.get("alignment", {}).get("kind", "—"))),
    ]


def report_figure(scene: Scene, run_dir: Path, metrics: dict[str, Any], views: list[int]):
    """The matplotlib figure of :func:`write_report` (rows = views)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from tpmvs import polarimetry
    from tpmvs.evaluate.distances import load_mesh
    from tpmvs.evaluate.normals import angular_error_deg

    th = scene.thermal
    mesh_path = Path(metrics.get("mesh", run_dir / "mesh.ply"))
    mesh = load_mesh(mesh_path) if mesh_path.exists() else None
    cols = ["thermal s0", "input AoLP", "DoLP", "recovered normals", "GT normals", "error (deg)"]
    cols += ["mesh render"]
    fig, axes = plt.subplots(len(views), len(cols), figsize=(2.3 * len(cols), 2.0 * len(views)))
    axes = np.atleast_2d(axes)
    for r, i in enumerate(views):
        cam, mask = th.cameras[i], np.asarray(th.masks[i], bool)
        s = th.stokes[i] if th.stokes is not None else None
        gt = scene.gt.thermal_normals[i] if scene.gt.thermal_normals is not None else None
        pred = _load_pred_normals(run_dir, i)
        panels: list[Any] = [
            s[..., 0] if s is not None else None,
            polarimetry.aolp_to_rgb(th.aolp[i], mask) if th.aolp is not None else None,
            polarimetry.dolp_to_rgb(polarimetry.dolp(s), mask=mask) if s is not None else None,
            normals_to_rgb(pred, cam.R) if pred is not None else None,
            normals_to_rgb(gt, cam.R) if gt is not None else None,
            None,
            None,
        ]
        if pred is not None and gt is not None:
            err = angular_error_deg(pred, gt)
            err[~(np.isfinite(pred).all(-1) & np.isfinite(gt).all(-1))] = np.nan
            panels[5] = err
        if mesh is not None:
            n_mesh, _ = render_normal_map(mesh, cam)
            panels[6] = shade_normals(n_mesh, cam.R)
        for c, img in enumerate(panels):
            ax = axes[r, c]
            ax.set_axis_off()
            if img is None:
                continue
            if c == 0:
                ax.imshow(img, cmap="inferno")
            elif c == 5:
                cmap = matplotlib.colormaps["jet"].with_extremes(bad="white")
                im = ax.imshow(np.ma.masked_invalid(img), cmap=cmap, vmin=0, vmax=30)
                fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02)
            else:
                ax.imshow(img)
            if r == 0:
                ax.set_title(cols[c], fontsize=9)
        axes[r, 0].text(-0.08, 0.5, f"view {i:03d}", transform=axes[r, 0].transAxes,
                        rotation=90, va="center", ha="right", fontsize=9)  # fmt: skip
    text = "   ".join(f"{k}: {v}" for k, v in _metric_rows(metrics)[:4])
    fig.suptitle(text, fontsize=10)
    fig.tight_layout()
    return fig


def write_report(
    scene: Scene, run_dir: str | Path, metrics: dict[str, Any], out_dir: str | Path | None = None,
    extra: dict[str, Any] | None = None, thermography: dict[str, Any] | None = None,
) -> Path:  # fmt: skip
    """Write ``report.png`` and ``report.html`` into ``out_dir`` (default ``run_dir``).

    Args:
        scene: the scene that was reconstructed (with ground truth).
        run_dir: the reconstruction folder (``mesh.ply``, ``normals/``).
        metrics: what :func:`tpmvs.evaluate.evaluate_run` returned.
        out_dir: where the report goes.
        extra: more rows for the HTML table (e.g. timings).
        thermography: ``{"summary", "metrics", "dir"}`` of a thermography run
            (:func:`tpmvs.thermography.run_thermography`, and
            :func:`tpmvs.evaluate.thermography.evaluate_thermography` or None): adds
            a section with its numbers and renders.

    Returns:
        The path of ``report.html``.
    """
    run_dir = Path(run_dir)
    out_dir = Path(out_dir) if out_dir is not None else run_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    views = pick_views(scene.thermal.n_views)
    save_figure(report_figure(scene, run_dir, metrics, views), out_dir / "report.png", dpi=90)
    rows = _metric_rows(metrics) + [(k, str(v)) for k, v in (extra or {}).items()]
    table = "\n".join(
        f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in rows
    )
    rel = os.path.relpath(run_dir, out_dir)
    page = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>tpmvs report</title>
<style>body{{font-family:sans-serif;max-width:1400px;margin:2em auto}}
th{{text-align:left;padding-right:2em}} img{{max-width:100%}}</style></head>
<body><h1>tpmvs reconstruction report</h1>
<p>Scene: <code>{html.escape(str(scene.root))}</code> — {scene.thermal.n_views} thermal views,
{scene.thermal.width}×{scene.thermal.height} px.</p>
<table>{table}</table>
<p><img src="report.png" alt="inputs, recovered normals, errors, mesh render"></p>
<p>Files: <a href="{rel}/mesh.ply">mesh.ply</a> (world units),
<a href="{rel}/metrics.json">metrics.json</a>, <a href="{rel}/config.json">config.json</a>,
<a href="{rel}/normals/compare.png">normals/compare.png</a>, error maps in
<code>{html.escape(rel)}/eval/</code>.</p>
{_confidence_section(run_dir, out_dir)}
{_thermography_section(thermography, out_dir)}
<details><summary>metrics.json</summary><pre>{
        html.escape(json.dumps(metrics, indent=1, default=str)[:20000])
    }</pre></details>
</body></html>
"""
    return atomic_write_text(out_dir / "report.html", page)


def _confidence_section(run_dir: Path, out_dir: Path) -> str:
    """HTML of the run's confidence map (``tpmvs.recon.confidence``; "" without one)."""
    png, js = run_dir / "confidence.png", run_dir / "confidence.json"
    if not (png.exists() and js.exists()):
        return ""
    from tpmvs._safe_json import read_json
    from tpmvs.errors import SceneError

    try:  # a run folder may come from someone else: bounded, plain JSON only
        c = read_json(js)
        weak, off = 100 * float(c["weak_share"]), 100 * float(c["residual_over_15deg_share"])
    except (SceneError, KeyError, TypeError, ValueError):
        return ""
    rel = html.escape(os.path.relpath(png, out_dir))
    return f"""<h2>Where the data hold the surface</h2>
<p>{weak:.1f} % of the surface rests on less than one effective view of polarization
(grey), {off:.1f} % disagrees with the measured AoLP by more than 15° (yellow); the rest
is shaped by the data. No ground truth is needed for this map
(<code>confidence.ply</code> holds it per vertex).</p>
<p><img src="{rel}" alt="confidence map"></p>"""


def _thermography_section(th: dict[str, Any] | None, out_dir: Path) -> str:
    """HTML of the 3D-thermography section of the report ("" without one)."""
    if not th:
        return ""
    s, m = th["summary"], th.get("metrics")
    rel = os.path.relpath(Path(th["dir"]), out_dir)
    T, Tn = s.get("temperature_K", {}), s.get("temperature_naive_K", {})

    def k(x: Any) -> str:
        return "—" if x is None else f"{float(x):.2f} K"

    rows = [
        ("temperature min / mean / max", " / ".join(k(T.get(q)) for q in ("min", "mean", "max"))),
        ("naive 2D answer, mean", k(Tn.get("mean"))),
        ("median uncertainty", k(s.get("temperature_std_K", {}).get("median"))),
        ("refractive index η by region", ", ".join(
            f"{r['eta_weighted_mean']:.3f} ({100 * r['share']:.0f} %)" for r in s["eta_regions"])),
    ]  # fmt: skip
    if m:
        c, n = m["corrected"], m["naive"]
        rows += [
            ("mean |T error|, corrected / naive", f"{k(c['mae_K'])} / {k(n['mae_K'])}"),
            ("at θ > 60°, corrected / naive",
             f"{k(c['silhouette_mae_K'])} / {k(n['silhouette_mae_K'])}"),
            ("η per part (truth → median)", ", ".join(
                f"{p['eta_true']:.2f} → {p['eta_median']:.3f}" for p in m["eta_parts"])),
        ]  # fmt: skip
    table = "\n".join(
        f"<tr><th>{html.escape(a)}</th><td>{html.escape(b)}</td></tr>" for a, b in rows
    )
    imgs = [f for f in ("temperature.png", "temperature_naive.png", "temperature_error.png",
                        "eta.png") if (Path(th["dir"]) / f).exists()]  # fmt: skip
    pics = "\n".join(f'<p><img src="{rel}/{f}" alt="{f}"></p>' for f in imgs)
    note = "" if s.get("absolute", True) else f"<p><b>{html.escape(s['note'])}</b></p>"
    return f"""<h2>3D thermography</h2>
<p>Temperature and refractive index per vertex of the mesh, from the thermal
images: each view's zenith angle corrects the emissivity, the DoLP gives η. Beside
it, the naive 2D answer (one emissivity for every angle, as a 2D thermal camera is
set). Files: <a href="{rel}/mesh.ply">mesh.ply</a> (per-vertex temperature_K, eta,
n_views, temperature_std_K), <a href="{rel}/mesh_colored.ply">mesh_colored.ply</a>,
<a href="{rel}/summary.json">summary.json</a>.</p>
{note}<table>{table}</table>
{pics}"""
