"""The comparison table (Markdown) and figure (matplotlib) of ``run_benchmark``.

The figure follows the paper's results figure: per object, the thermal
intensity s0, the visible and thermal AoLP, then per method the recovered shape
(shaded), its normal map and its angular error map, with the Chamfer distance
under the shape and the mean angular error under the error map; the best value
of each object is printed in magenta.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from tpmvs._safe_json import read_json
from tpmvs.evaluate.align import Alignment
from tpmvs.evaluate.distances import load_mesh
from tpmvs.evaluate.normals import angular_error_deg, render_normal_map
from tpmvs.evaluate.report import save_figure
from tpmvs.polarimetry.colormap import normals_to_rgb, shade_normals

BEST = "#d400d4"  # magenta, as in the paper


def _best(rows: list[dict[str, Any]], key: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for r in rows:
        v = r.get(key)
        if v is not None and math.isfinite(v):
            out[r["object"]] = min(out.get(r["object"], math.inf), v)
    return out


def results_table(rows: list[dict[str, Any]]) -> str:
    """Markdown table of the rows of ``run_benchmark``; the best Chamfer distance
    and normal error of each object in bold."""
    best_cd, best_ne = _best(rows, "chamfer"), _best(rows, "normal_mae_deg")
    head = (
        "| object | visible material | method | input | Chamfer (mm) | Chamfer / diag (%) "
        "| normal MAE (°) | normal median (°) | F-score | coverage | train (s) |"
    )
    lines = [head, "|" + "---|" * 11]

    def fmt(v: Any, f: str, best: float | None = None) -> str:
        if v is None or not math.isfinite(v):
            return "–"
        s = format(v, f)
        return f"**{s}**" if best is not None and v == best else s

    for r in rows:
        o = r["object"]
        cd = fmt(
            r["chamfer"] * 1e3 if r["chamfer"] is not None else None,
            ".3f",
            best_cd.get(o, math.nan) * 1e3,
        )
        lines.append(
            f"| {o} | {r['material']} | {r['method']} | {r['modality']} | {cd} "
            f"| {fmt(100 * r['chamfer_rel'], '.2f')} "
            f"| {fmt(r['normal_mae_deg'], '.2f', best_ne.get(o))} "
            f"| {fmt(r['normal_median_deg'], '.2f')} | {fmt(r['fscore'], '.3f')} "
            f"| {fmt(r['coverage'], '.2f')} | {fmt(r['train_s'], '.0f')} |"
        )
    return "\n".join(lines) + "\n"


def _crop(mask: np.ndarray, margin: int = 3) -> tuple[slice, slice]:
    rows, cols = np.nonzero(mask)
    if rows.size == 0:
        return slice(None), slice(None)
    h, w = mask.shape
    return (
        slice(max(rows.min() - margin, 0), min(rows.max() + margin + 1, h)),
        slice(max(cols.min() - margin, 0), min(cols.max() + margin + 1, w)),
    )


def _method_panels(run_dir: Path, metrics: dict[str, Any], scene: Any, view: int):
    """Shape picture, normal map and error map of one run in thermal view ``view``."""
    cam = scene.thermal.cameras[view]
    gt = scene.gt.thermal_normals[view]
    mesh_path = run_dir / "mesh.ply"
    if not mesh_path.is_file():
        blank = np.ones((cam.height, cam.width, 3))
        return blank, blank, np.full((cam.height, cam.width), np.nan)
    a = metrics["alignment"]
    al = Alignment(a["kind"], np.asarray(a["R"]), np.asarray(a["t"]), float(a["scale"]))
    n, _ = render_normal_map(al.apply_mesh(load_mesh(mesh_path)), cam)
    both = np.isfinite(n).all(-1) & np.isfinite(gt).all(-1)
    err = np.full(n.shape[:2], np.nan)
    err[both] = angular_error_deg(n[both].astype(np.float64), gt[both].astype(np.float64))
    return shade_normals(n, cam.R), normals_to_rgb(n, cam.R), err


def comparison_figure(
    rows: list[dict[str, Any]],
    scenes: dict[str, Any],
    out: Path,
    path: Path,
    view: int = 0,
    max_error_deg: float = 45.0,
    dpi: int = 80,
) -> Path:
    """Draw the comparison figure (see the module docstring) to ``path``.

    Args:
        rows: ``run_benchmark`` rows (object, method, chamfer, normal_mae_deg, ...).
        scenes: loaded scenes by object name.
        out: benchmark folder holding ``runs/<object>/<method>/``.
        path: PNG to write.
        view: thermal view shown.
        max_error_deg: top of the error colour scale.
        dpi: resolution (small files by default).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from tpmvs.polarimetry import aolp_to_rgb

    objects = list(dict.fromkeys(r["object"] for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    by = {(r["object"], r["method"]): r for r in rows}
    best_cd, best_ne = _best(rows, "chamfer"), _best(rows, "normal_mae_deg")
    ncol = 3 + 3 * len(methods)
    fig, axes = plt.subplots(
        len(objects), ncol, figsize=(1.25 * ncol, 1.55 * len(objects) + 0.35), squeeze=False
    )
    cmap = matplotlib.colormaps["jet"].with_extremes(bad="white")
    heads = ["thermal s0", "visible AoLP", "thermal AoLP"]
    for m in methods:
        heads += [f"{m}: shape", f"{m}: normals", f"{m}: error"]
    for i, name in enumerate(objects):
        sc, th = scenes[name], scenes[name].thermal
        crop = _crop(th.masks[view])
        s0 = th.stokes[view, ..., 0]
        axes[i, 0].imshow(s0[crop], cmap="inferno")
        axes[i, 0].set_ylabel(name, fontsize=8)
        if sc.visible is not None and sc.visible.aolp is not None:
            vm = sc.visible.masks[view]
            vc = _crop(vm)
            axes[i, 1].imshow(aolp_to_rgb(sc.visible.aolp[view], vm)[vc])
        axes[i, 2].imshow(aolp_to_rgb(th.aolp[view], th.masks[view])[crop])
        for j, m in enumerate(methods):
            r = by.get((name, m))
            if r is None:
                continue
            metrics = read_json(out / "runs" / name / m / "metrics.json")
            shape, nrm, err = _method_panels(out / "runs" / name / m, metrics, sc, view)
            c = 3 + 3 * j
            axes[i, c].imshow(shape[crop])
            axes[i, c + 1].imshow(nrm[crop])
            im = axes[i, c + 2].imshow(err[crop], cmap=cmap, vmin=0, vmax=max_error_deg)
            cd, ne = r["chamfer"], r["normal_mae_deg"]
            axes[i, c].set_xlabel(
                f"CD {cd * 1e3:.2f} mm",
                fontsize=7,
                color=BEST if cd == best_cd.get(name) else "black",
            )
            axes[i, c + 2].set_xlabel(
                f"MAE {ne:.1f}°", fontsize=7, color=BEST if ne == best_ne.get(name) else "black"
            )
    for ax, h in zip(axes[0], heads):
        ax.set_title(h, fontsize=7)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
        for s in ax.spines.values():
            s.set_visible(False)
    if methods:
        h_in = fig.get_figheight()
        fig.subplots_adjust(
            left=0.03, right=0.95, bottom=0.2 / h_in, top=1 - 0.3 / h_in, wspace=0.06
        )
        cax = fig.add_axes((0.958, 0.25, 0.006, 0.5))
        cbar = fig.colorbar(im, cax=cax)
        cbar.set_label("angular error (°)", fontsize=7)
        cbar.ax.tick_params(labelsize=6)
    return save_figure(fig, path, dpi=dpi)
