"""Files of ``OUT/thermography/``: PLYs, renders with a colour bar, ``summary.json``.

* ``mesh.ply`` — binary PLY, the run's mesh with per-vertex float properties
  ``temperature_K``, ``temperature_std_K``, ``eta``, ``eta_std``,
  ``temperature_naive_K``, ``temperature_naive_grazing_K`` (the naive answer over
  the views at θ > 60° only) and int ``n_views``, ``n_views_grazing`` (NaN where no view sees the
  vertex); trimesh, MeshLab and Open3D read them as vertex scalars.
* ``mesh_colored.ply`` — the same mesh with RGB vertex colours of the temperature.
* ``temperature.png`` — three views of the temperature with a colour bar, and
  ``temperature_naive.png`` beside it (the constant-emissivity 2D answer);
  ``eta.png`` — η in the same views.
* ``summary.json`` — min/mean/max temperature, η (overall and per region),
  uncertainties, radiometry, noise, settings and timings.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from tpmvs._atomic import atomic_path, atomic_write_bytes, atomic_write_json
from tpmvs.data.types import Scene
from tpmvs.geometry import Camera
from tpmvs.physics import band_temperature
from tpmvs.simulate.raycast import MeshCaster
from tpmvs.thermography.estimate import ThermographyConfig, ThermographyResult
from tpmvs.thermography.radiometry import Radiometry

PROPERTIES = (
    ("temperature_K", "f4"),
    ("temperature_std_K", "f4"),
    ("eta", "f4"),
    ("eta_std", "f4"),
    ("temperature_naive_K", "f4"),
    ("temperature_naive_grazing_K", "f4"),
    ("n_views", "i4"),
    ("n_views_grazing", "i4"),
)
_PLY_TYPES = {"f4": "float", "i4": "int", "u1": "uchar"}


def ply_bytes(
    vertices: np.ndarray, faces: np.ndarray, props: dict[str, np.ndarray], kinds: dict[str, str]
) -> bytes:
    """A binary little-endian PLY: vertices ``(V, 3)`` (float), extra per-vertex
    properties ``props`` of numpy kinds ``kinds`` (``f4``, ``i4``, ``u1``), faces."""
    V, F = len(vertices), len(faces)
    dtype = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    dtype += [(n, "<" + kinds[n]) for n in props]
    vert = np.empty(V, dtype=dtype)
    for i, c in enumerate("xyz"):
        vert[c] = vertices[:, i]
    for n, a in props.items():
        vert[n] = a
    face = np.empty(F, dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    face["n"], face["idx"] = 3, faces
    head = [
        "ply",
        "format binary_little_endian 1.0",
        "comment tpmvs thermography",
        f"element vertex {V}",
    ]
    head += [f"property float {c}" for c in "xyz"]
    head += [f"property {_PLY_TYPES[kinds[n]]} {n}" for n in props]
    head += [f"element face {F}", "property list uchar int vertex_indices", "end_header"]
    return ("\n".join(head) + "\n").encode("ascii") + vert.tobytes() + face.tobytes()


def colorize(values: np.ndarray, vmin: float, vmax: float, cmap: str = "inferno") -> np.ndarray:
    """``(..., 3)`` uint8 colours of ``values`` (NaN → grey)."""
    import matplotlib

    x = (np.asarray(values, dtype=np.float64) - vmin) / max(vmax - vmin, 1e-12)
    rgb = matplotlib.colormaps[cmap](np.clip(np.nan_to_num(x, nan=0.0), 0, 1))[..., :3]
    rgb[~np.isfinite(values)] = 0.6
    return (rgb * 255).round().astype(np.uint8)


def upscaled(cam: Camera, factor: int) -> Camera:
    """The same camera with ``factor`` times the pixels (pixel centres kept, SPEC §1)."""
    K = cam.K.copy()
    K[:2, :2] *= factor
    K[:2, 2] = (K[:2, 2] + 0.5) * factor - 0.5
    return Camera(K, cam.R, cam.t, cam.width * factor, cam.height * factor)


def render_vertex_values(
    caster: MeshCaster, cam: Camera, values: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Barycentric interpolation of per-vertex ``values`` ``(V,)`` at every pixel of
    ``cam``: ``(H, W)`` values (NaN off the mesh) and ``(H, W)`` |cos| of the
    view angle (for shading)."""
    from tpmvs.geometry import pixel_grid, pixel_rays

    H, W = cam.height, cam.width
    o, d = pixel_rays(pixel_grid(W, H).reshape(-1, 2), cam.K, cam.R, cam.t)
    o = np.ascontiguousarray(np.broadcast_to(o, d.shape))
    out = np.full(H * W, np.nan)
    shade = np.zeros(H * W)
    tri, ray, loc = caster.first_hit_ids(o, d)
    if len(ray):
        mesh = caster.mesh
        faces = np.asarray(mesh.faces)[tri]
        bary = trimesh.triangles.points_to_barycentric(mesh.triangles[tri], loc)
        out[ray] = (values[faces] * bary).sum(1)
        shade[ray] = np.abs((mesh.face_normals[tri] * d[ray]).sum(1))
    return out.reshape(H, W), shade.reshape(H, W)


def pick_views(n_views: int, k: int = 3) -> list[int]:
    """``k`` views spread evenly over the turntable."""
    return sorted({round(i * n_views / k) % n_views for i in range(k)})


def render_figure(
    path: str | Path,
    mesh: trimesh.Trimesh,
    cameras: list[Camera],
    values: np.ndarray,
    vmin: float,
    vmax: float,
    label: str,
    title: str,
    cmap: str = "inferno",
    factor: int = 2,
    caster: MeshCaster | None = None,
) -> Path:
    """A row of renders of per-vertex ``values`` from ``cameras`` with one colour bar."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    caster = caster or MeshCaster(mesh)
    n = len(cameras)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n + 1.2, 3.2), squeeze=False)
    norm = matplotlib.colors.Normalize(vmin, vmax)
    sm = matplotlib.cm.ScalarMappable(norm, matplotlib.colormaps[cmap])
    for ax, cam in zip(axes[0], cameras):
        img, shade = render_vertex_values(caster, upscaled(cam, factor), values)
        rgb = colorize(img, vmin, vmax, cmap).astype(np.float64) / 255
        rgb *= (0.8 + 0.2 * shade)[..., None]
        rgb[~np.isfinite(img) & (shade == 0)] = 1.0
        ys, xs = np.nonzero(shade > 0)
        if len(ys):
            pad = 4 * factor
            y0, y1 = max(ys.min() - pad, 0), min(ys.max() + pad, img.shape[0])
            x0, x1 = max(xs.min() - pad, 0), min(xs.max() + pad, img.shape[1])
            rgb = rgb[y0:y1, x0:x1]
        ax.imshow(rgb)
        ax.set_axis_off()
    fig.suptitle(title, fontsize=10)
    fig.colorbar(sm, ax=list(axes[0]), fraction=0.025, pad=0.02, label=label)
    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, format="png")
    finally:
        plt.close(fig)
    return path


def _stats(x: np.ndarray) -> dict[str, float]:
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return {}
    p = np.percentile(x, [5, 50, 95])
    return {
        "min": float(x.min()),
        "mean": float(x.mean()),
        "max": float(x.max()),
        "p5": float(p[0]),
        "median": float(p[1]),
        "p95": float(p[2]),
    }


def eta_regions(eta: np.ndarray, eta_std: np.ndarray, min_gap: float = 0.1) -> list[dict]:
    """Regions of distinct refractive index: a precision-weighted two-means split of
    the vertices' η, kept when the two means differ by more than ``min_gap`` and
    each holds at least 3 % of the vertices; else one region."""
    ok = np.isfinite(eta) & np.isfinite(eta_std) & (eta_std > 0)
    e, w = eta[ok], 1.0 / np.maximum(eta_std[ok], 1e-4) ** 2
    if len(e) == 0:
        return []
    regions = [np.ones(len(e), bool)]
    lo, hi = np.percentile(e, [10, 90])
    if hi - lo > min_gap:
        c = np.array([lo, hi])
        for _ in range(50):
            lab = np.abs(e[:, None] - c[None]).argmin(1)
            c_new = np.array(
                [
                    np.average(e[lab == k], weights=w[lab == k]) if (lab == k).any() else c[k]
                    for k in range(2)
                ]
            )
            if np.allclose(c_new, c):
                break
            c = c_new
        shares = np.bincount(lab, minlength=2) / len(e)
        if abs(c[1] - c[0]) > min_gap and shares.min() >= 0.03:
            regions = [lab == k for k in range(2)]
    out = []
    for sel in regions:
        ws = w[sel]
        mean = float(np.average(e[sel], weights=ws))
        out.append(
            {
                "vertices": int(sel.sum()),
                "share": float(sel.mean()),
                "eta_weighted_mean": mean,
                "eta_median": float(np.median(e[sel])),
                "eta_std_of_mean": float(1 / np.sqrt(ws.sum())),
            }
        )
    return out


def summary_dict(
    res: ThermographyResult, rad: Radiometry, info: dict, cfg: ThermographyConfig
) -> dict[str, Any]:
    """The contents of ``summary.json``."""
    seen = res.n_views > 0
    rel = not rad.absolute
    return {
        "format": "tpmvs-thermography/1",
        "absolute": rad.absolute,
        "note": (
            "no radiometric calibration: refractive index and relative temperature only "
            "(the temperatures assume a 23 C environment and are not absolute)"
        )
        if rel
        else "temperatures in kelvin from the scene's radiometry",
        "radiometry": {
            "gain": rad.gain,
            "offset": rad.offset,
            "band_um": [b * 1e6 for b in rad.band_m],
            "source": rad.source,
        },
        "vertices": len(seen),
        "vertices_seen": int(seen.sum()),
        "observations": len(res.obs),
        "views_per_vertex": _stats(res.n_views[seen].astype(float)),
        "temperature_K": _stats(res.temperature_K),
        "temperature_naive_K": _stats(res.temperature_naive_K),
        "temperature_std_K": _stats(res.temperature_std_K),
        "eta": _stats(res.eta),
        "eta_std": _stats(res.eta_std),
        "eta_regions": eta_regions(res.eta, res.eta_std),
        "environment": {
            "radiance": res.env_radiance,
            "temperature_K": float(band_temperature(res.env_radiance, *rad.band_m)),
        },
        "noise": {
            "sigma_s0": res.sigma_s0,
            "sigma_s1": res.sigma_s1,
            "source": info.get("noise_source"),
        },
        "normal_std_deg": res.normal_std_deg,
        "chi2_reduced": res.chi2_red,
        "solver": res.info,
        "config": asdict(cfg),
        "naive": f"constant emissivity {cfg.naive_emissivity} at every angle, mean over views",
        "seconds": info.get("seconds", {}),
    }


def write_outputs(
    out: str | Path,
    mesh: trimesh.Trimesh,
    scene: Scene,
    res: ThermographyResult,
    rad: Radiometry,
    info: dict,
    cfg: ThermographyConfig,
    renders: bool = True,
    mesh_file: str | Path | None = None,
) -> dict[str, Any]:
    """Write every file of the module docstring into ``out``; return the summary."""
    import time

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    props = {n: getattr(res, n) for n, _ in PROPERTIES}
    kinds = dict(PROPERTIES)
    V = np.asarray(mesh.vertices)
    F = np.asarray(mesh.faces)
    atomic_write_bytes(out / "mesh.ply", ply_bytes(V, F, props, kinds))
    T = res.temperature_K
    lo, hi = np.nanpercentile(T, [1, 99]) if np.isfinite(T).any() else (0.0, 1.0)
    naive = res.temperature_naive_K
    if np.isfinite(naive).any():
        lo = min(lo, float(np.nanpercentile(naive, 1)))
    hi = max(hi, lo + 0.5)
    rgb = colorize(T, lo, hi)
    col = {"red": rgb[:, 0], "green": rgb[:, 1], "blue": rgb[:, 2]}
    atomic_write_bytes(out / "mesh_colored.ply", ply_bytes(V, F, col, dict.fromkeys(col, "u1")))
    summary = summary_dict(res, rad, info, cfg)
    summary["mesh"] = str(mesh_file) if mesh_file is not None else None
    summary["colour_range_K"] = [float(lo), float(hi)]
    files = ["mesh.ply", "mesh_colored.ply"]
    if renders:
        caster = MeshCaster(mesh)
        cams = [scene.thermal.cameras[i] for i in pick_views(scene.thermal.n_views)]
        unit = "K" if rad.absolute else "K, relative"
        render_figure(
            out / "temperature.png",
            mesh,
            cams,
            T,
            lo,
            hi,
            f"temperature ({unit})",
            "temperature, angle- and η-corrected",
            caster=caster,
        )
        render_figure(
            out / "temperature_naive.png",
            mesh,
            cams,
            naive,
            lo,
            hi,
            f"temperature ({unit})",
            f"naive 2D answer (emissivity {cfg.naive_emissivity} everywhere)",
            caster=caster,
        )
        e = res.eta
        elo, ehi = np.nanpercentile(e, [2, 98]) if np.isfinite(e).any() else (1.0, 2.0)
        render_figure(
            out / "eta.png",
            mesh,
            cams,
            e,
            elo,
            max(ehi, elo + 0.05),
            "refractive index η",
            "refractive index from the DoLP",
            cmap="viridis",
            caster=caster,
        )
        files += ["temperature.png", "temperature_naive.png", "eta.png"]
    summary["seconds"]["write"] = time.perf_counter() - t0
    summary["files"] = files
    atomic_write_json(out / "summary.json", summary)
    return summary
