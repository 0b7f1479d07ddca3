"""The shape suite: one preset on every object users stand for, one table and one figure.

Objects: the meshes of ``../shared/data/meshes`` (skipped, with the reason, where that
folder is absent), the built-ins (vase, bottle, tumbler; the sphere as a sanity row)
and the procedural stress shapes of :mod:`tpmvs.simulate.stress` (thin rods and fins
of 1-3 px, creases and grooves, a deep cup, relief at three scales, a base on the
turntable). For each object it simulates the scene (cached under ``--cache``: the
same object and capture options reuse the folder), reconstructs it with the preset
(``tpmvs.recon.reconstruct``, the code behind ``tpmvs reconstruct``), evaluates it
(``tpmvs.evaluate.evaluate_run``: whole-surface and observed-surface Chamfer, normal
error, per-region diagnostics) and writes ``OUT/suite.md``, ``OUT/suite.csv`` and
``OUT/suite.png``.

Example (the numbers of ``benchmarks/results/suite.md``)::

    cpuslot python benchmarks/bench_suite.py --preset fast --out /tmp/suite/fast
    cpuslot python benchmarks/bench_suite.py --preset fast --objects spot vase \\
        --set field.grid_options.max_res=192 --out /tmp/suite/fast_192
    python benchmarks/bench_suite.py --out /tmp/suite/fast --table-only \\
        --compare /tmp/suite/other     # ratios against another run of the suite

Each object's row is kept in ``OUT/<object>/row.json``; an object with a row is not
run again (``--redo`` to force), so two invocations with different ``--objects`` can
share one ``OUT`` and the table gathers every row found there.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
MESHES = REPO.parent / "shared" / "data" / "meshes"
MESH_OBJECTS = ("bunny", "penguin", "spot", "fuze_bottle")
MESH_UP = {"fuze_bottle": "z"}  # ../shared/data/README.md: the others are y-up OBJs
BUILTIN_OBJECTS = ("vase", "bottle", "tumbler", "sphere")
TARGET_CHAMFER_PCT, TARGET_NORMAL_DEG = 0.15, 5.0  # issue 12, fast, every object
TARGET_MEDIAN = (0.10, 3.5)


def stress_objects() -> tuple[str, ...]:
    from tpmvs.simulate.objects import STRESS_SHAPES

    return STRESS_SHAPES


def all_objects() -> tuple[str, ...]:
    return MESH_OBJECTS + BUILTIN_OBJECTS + stress_objects()


def group(name: str) -> str:
    if name in MESH_OBJECTS:
        return "mesh"
    return "built-in" if name in BUILTIN_OBJECTS else "stress"


def source(name: str, meshes: Path) -> tuple[str | None, str]:
    """What ``load_object`` takes for ``name``, or None and the reason it is skipped."""
    if name in MESH_OBJECTS:
        path = meshes / f"{name}.obj"
        return (str(path), "") if path.is_file() else (None, f"{path} is absent")
    return name, ""


def capture_tag(
    views: int,
    elevations: list[float],
    size: tuple[int, int] = (320, 256),
    subpixels: int = 1,
    average: int = 1,
    mosaic: bool = False,
) -> str:
    """The cache folder's capture part: ``v24_e20``, ``v24_e20_-10``, ``v24_e20_640x512``,
    ``v24_e20_ss3`` (3×3 rays per pixel), ``v24_e20_avg16`` (16 frames per image),
    ``v24_e20_mosaic`` (a mosaic camera of twice the size's raw pixels, superpixel
    demosaicing)."""
    tag = f"v{views}_e" + "_".join(f"{e:g}" for e in elevations)
    tag = tag if tuple(size) == (320, 256) else tag + f"_{size[0]}x{size[1]}"
    tag = tag if subpixels == 1 else tag + f"_ss{subpixels}"
    tag = tag if average == 1 else tag + f"_avg{average}"
    return tag + "_mosaic" if mosaic else tag


def scene_for(
    name: str,
    src: str,
    cache: Path,
    views: int,
    elevations: list[float],
    max_edge_px: float | None = 2.0,
    size: tuple[int, int] = (320, 256),
    subpixels: int = 1,
    average: int = 1,
    mosaic: bool = False,
) -> Path:
    """The cached scene folder of ``name`` (simulated on first use); ``max_edge_px``
    goes to ``load_object`` (None: the mesh as it is, cached apart as ``__raw``);
    ``size``: the sensor's width and height in pixels, with the default lens (the
    object fills the same share of a larger frame, so it spans more pixels);
    ``subpixels``: ``SimConfig.subpixels`` (rays per pixel side); ``average``:
    ``SimConfig.n_average`` (frames averaged per polarizer image); ``mosaic``: a
    single-shot mosaic camera (IMX250MZR layout) of ``2 × size`` raw pixels, one ray
    per raw pixel, demosaiced by super-pixels to ``size`` (the rotating polarizer's
    field of view, output size and noise per angle image)."""
    from tpmvs.simulate import SimConfig, load_object, simulate_scene
    from tpmvs.simulate.config import Sensor

    raw = "__raw" if max_edge_px is None else ""
    tag = capture_tag(views, elevations, size, subpixels, average, mosaic)
    folder = cache / f"{name}__{tag}{raw}"
    if (folder / "scene.json").is_file():
        return folder
    raw_size = (2 * int(size[0]), 2 * int(size[1])) if mosaic else tuple(map(int, size))
    config = SimConfig(
        sensor=Sensor(width=raw_size[0], height=raw_size[1]),
        n_views=views,
        elevation_deg=elevations[0],
        elevations_deg=tuple(elevations) if len(elevations) > 1 else None,
        subpixels=int(subpixels),
        n_average=int(average),
        thermal_mosaic=bool(mosaic),
        # the raw frame's pixels as they are: demosaiced_scene() makes the other methods
        mosaic_demosaic="superpixel",
    )
    if max_edge_px is not None:  # load_object counts pixels of the 320-wide default camera
        max_edge_px = max_edge_px * 320 / int(size[0])
    mesh = load_object(src, up=MESH_UP.get(name, "y"), max_edge_px=max_edge_px)
    simulate_scene(mesh, folder, config, progress=False, object_name=name)
    return folder


MASK_RULES = {
    # tpmvs.polarimetry.thermal_mask's defaults on the Stokes image, as `tpmvs ingest` does
    "thermal": {"stokes": True},
    "s0": {"stokes": False},  # the same cut from s0 alone (its edge not refined)
    "otsu": {"stokes": False, "level": "otsu", "radius": 2, "max_hole": None},  # until 2026-12-21
}


def _mask_choice(text: str) -> str:
    if text in ("gt", *MASK_RULES):
        return text
    try:
        ok = text.startswith("level=") and 0 < float(text[6:]) < 1
    except ValueError:
        ok = False
    if not ok:
        raise argparse.ArgumentTypeError(
            f"{text!r}: one of gt, {', '.join(MASK_RULES)} or level=X with 0 < X < 1"
        )
    return text


def masked_scene(scene_dir: Path, masks: str) -> Path:
    """The scene with its masks as a capture would make them from its thermal images.

    ``masks`` is a key of ``MASK_RULES``, or ``"level=X"`` (the default rule cut at
    X, on the Stokes image), or ``"gt"`` (the simulator's own masks: the scene as it
    is). The copy sits beside the scene as ``<scene>_m<masks>``, with the rule it was
    made by in ``mask_rule.json`` (made again when the rule has changed). The ground
    truth is unchanged, so the evaluation is the same."""
    import shutil

    import cv2

    from tpmvs.data.io import load_scene
    from tpmvs.polarimetry import mask as M

    if masks == "gt":
        return scene_dir
    if masks.startswith("level="):
        rule = {"stokes": True, "level": float(masks[6:])}
    else:
        rule = dict(MASK_RULES[masks])
    made_by = {
        "rule": rule,
        **{k: getattr(M, k) for k in ("DEFAULT_LEVEL", "MIN_SEPARATION", "EDGE_COVERAGE")},
        **{k: getattr(M, k) for k in ("EMISSIVITY_FLOOR", "FIT_WINDOW", "MAX_FIT_RESIDUAL")},
    }
    kwargs = {k: v for k, v in rule.items() if k != "stokes"}
    folder = scene_dir.parent / f"{scene_dir.name}_m{masks}"
    stamp = folder / "mask_rule.json"
    if stamp.is_file() and json.loads(stamp.read_text()) == made_by:
        return folder
    th = load_scene(scene_dir, modalities=("thermal",)).thermal
    tmp = folder.with_name(folder.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(scene_dir, tmp)
    files = sorted((tmp / "thermal" / "masks").glob("*.png"))
    if len(files) != th.n_views:
        raise SystemExit(f"{scene_dir}: {len(files)} mask files for {th.n_views} views")
    for f, s in zip(files, np.asarray(th.stokes)):
        m = M.thermal_mask(s if rule["stokes"] else s[..., 0], **kwargs)
        cv2.imwrite(str(f), np.where(m, 255, 0).astype(np.uint8))
    (tmp / "mask_rule.json").write_text(json.dumps(made_by))
    shutil.rmtree(folder, ignore_errors=True)
    tmp.rename(folder)
    return folder


def demosaiced_scene(scene_dir: Path, method: str) -> Path:
    """The mosaic scene with its polarizer images demosaiced again by ``method`` (a
    super-pixel-resolution one: ``superpixel`` or ``centred``).

    A superpixel scene's four angle images are the raw frame's pixels rearranged
    (:func:`tpmvs.polarimetry.mosaic.mosaic` puts them back), so the noisy raw frame is
    exact and only the demosaicing differs. The copy sits beside the scene as
    ``<scene>_d<method>``; masks, cameras and ground truth are the scene's."""
    import shutil

    import tifffile

    from tpmvs.polarimetry.mosaic import demosaic, mosaic

    if method == "superpixel":
        return scene_dir
    if method != "centred":
        raise SystemExit(f"--mosaic {method}: only superpixel and centred are in the suite")
    meta = json.loads((scene_dir / "scene.json").read_text())
    mos = meta["modalities"]["thermal"]["mosaic"]
    layout = tuple(tuple(r) for r in mos["layout"])
    if mos.get("demosaic", "superpixel") != "superpixel":
        raise SystemExit(
            f"{scene_dir}: demosaiced by {mos['demosaic']!r}; the raw frame can only be "
            "recovered from a superpixel scene (simulate it again)"
        )
    folder = scene_dir.parent / f"{scene_dir.name}_d{method}"
    made_by = {"method": method, "s0": "the block's own"}  # centred before 2026-12-22: blurred
    stamp = folder / "demosaic.json"
    if stamp.is_file() and json.loads(stamp.read_text()) == made_by:
        return folder
    tmp = folder.with_name(folder.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(scene_dir, tmp)
    angles = [f"{a:03d}" for a in meta["modalities"]["thermal"]["polarizer_angles_deg"]]
    for v in range(int(meta["modalities"]["thermal"]["views"])):
        files = [tmp / "thermal" / "images" / f"{v:03d}_{a}.tiff" for a in angles]
        stack = np.stack([tifffile.imread(f) for f in files], axis=-1)
        again = demosaic(mosaic(stack, layout), layout, method).images
        for k, f in enumerate(files):
            tifffile.imwrite(f, again[..., k].astype(stack.dtype))
    mos["demosaic"] = method
    (tmp / "scene.json").write_text(json.dumps(meta, indent=1))
    (tmp / "demosaic.json").write_text(json.dumps(made_by))
    shutil.rmtree(folder, ignore_errors=True)
    tmp.rename(folder)
    return folder


def run_object(name: str, scene_dir: Path, out: Path, args) -> dict:
    """Reconstruct and evaluate one object; returns its row (also ``out/row.json``)."""
    import torch

    from tpmvs._atomic import atomic_write_json
    from tpmvs.data.io import load_scene
    from tpmvs.evaluate import evaluate_run
    from tpmvs.recon.config import preset, with_overrides
    from tpmvs.recon.trainer import reconstruct

    torch.set_num_threads(args.threads)
    cfg = with_overrides(preset(args.preset), args.set)
    cfg.progress = False
    cfg.normal_maps = False
    cfg.confidence_map = False  # written by reconstruct; the suite times training and mesh
    cfg.cpu_threads = args.threads
    scene = load_scene(scene_dir, modalities=("thermal",))
    t, c = time.perf_counter(), time.process_time()
    if args.from_run:
        res, source = remesh(scene, cfg, Path(args.from_run) / name, out)
    else:
        res, source = reconstruct(scene, out, cfg), None
    wall, cpu = time.perf_counter() - t, (time.process_time() - c) / args.threads
    m = evaluate_run(out, scene, error_maps=False, progress=False)
    reg = m.get("regions", {})
    row = {
        "object": name,
        "group": group(name),
        "chamfer_pct": 100 * m["chamfer_rel"],
        "chamfer_obs_pct": 100 * reg["chamfer_observed_rel"] if reg else float("nan"),
        "normal_deg": m["normal_mae_deg"],
        "normal_median_deg": m["normal_median_deg"],
        "coverage": m["coverage"],
        "fscore": m["fscore"],
        "unobserved_share": reg.get("unobserved_share", float("nan")),
        "thin_recall": reg.get("thin_recall", float("nan")),
        "worst_band_recall": worst_band_recall(reg),
        "steps": res.steps,
        "train_cpu_min": res.train_s / 60 if args.threads == 1 else float("nan"),
        "cpu_min": cpu / 60,
        "wall_min": wall / 60,
        "preset": args.preset,
        "overrides": args.set,
        "scene": str(scene_dir),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": platform.processor() or platform.machine(),
        "threads": args.threads,
    }
    if source is not None:  # trained by another run: its training time, this extraction
        row.update({k: source[k] for k in ("steps", "train_cpu_min", "cpu_min", "wall_min")})
        row["from_run"], row["remesh_cpu_min"] = args.from_run, cpu / 60
    atomic_write_json(out / "row.json", row)
    return row


def worst_band_recall(regions: dict) -> float:
    """The lowest recall of the height bands that views see (unseen share < 0.1).

    Coverage hardly moves when a thin part's tip is lost (the spindle at seed 1:
    0.992), but that band's recall does (0.25; 1.00 at seed 0, whose worst band is
    0.74, where the rod meets the base). Bands a tenth or more unseen (a base with one
    ring) are left out: there recall falls for want of views, not of the method."""
    bands = [
        b["recall"]
        for b in regions.get("by_height", [])
        if b.get("unobserved_share", 1.0) < 0.1 and np.isfinite(b.get("recall", float("nan")))
    ]
    return float(min(bands)) if bands else float("nan")


def remesh(scene, cfg, source: Path, out: Path):
    """Mesh the field trained in the suite run folder ``source`` with ``cfg``'s mesh
    options (no training); returns a result with ``steps`` and the source's row."""
    from types import SimpleNamespace

    import torch

    from tpmvs.recon.checkpoint import load_checkpoint
    from tpmvs.recon.trainer import Run, _finish

    run = Run(scene, cfg, torch.device("cpu"))
    run.load(load_checkpoint(source / "checkpoints" / "latest.pt", torch.device("cpu")))
    out.mkdir(parents=True, exist_ok=True)
    _finish(run, out, cfg)
    return SimpleNamespace(steps=run.step, train_s=float("nan")), json.loads(
        (source / "row.json").read_text()
    )


COLUMNS = (
    ("object", "object", "{}"),
    ("group", "group", "{}"),
    ("chamfer_pct", "Chamfer % (all)", "{:.3f}"),
    ("chamfer_obs_pct", "Chamfer % (observed)", "{:.3f}"),
    ("normal_deg", "normal MAE °", "{:.2f}"),
    ("normal_median_deg", "median °", "{:.2f}"),
    ("coverage", "coverage", "{:.3f}"),
    ("fscore", "F@1%", "{:.3f}"),
    ("unobserved_share", "unseen GT share", "{:.3f}"),
    ("thin_recall", "recall, r<2px", "{:.3f}"),
    ("worst_band_recall", "worst height band's recall", "{:.2f}"),
    ("cpu_min", "CPU min", "{:.2f}"),
    ("wall_min", "wall min", "{:.2f}"),
)


def _num(v) -> float:
    return float("nan") if v is None else float(v)


def _fmt(fmt: str, v) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "—"
    return fmt.format(v)


def meets(row: dict) -> bool:
    ch = _num(row["chamfer_obs_pct"])
    if not np.isfinite(ch):  # no observed-surface figure: judge the whole surface
        ch = _num(row["chamfer_pct"])
    return ch <= TARGET_CHAMFER_PCT and _num(row["normal_deg"]) <= TARGET_NORMAL_DEG


def write_table(out: Path, rows: list[dict], skipped: dict, compare: dict | None) -> str:
    from tpmvs._atomic import atomic_write_text

    head = [c[1] for c in COLUMNS] + ["meets 0.15 % / 5°"]
    if compare:
        head += ["Chamfer obs ratio", "normal ratio"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [_fmt(f, r.get(k, float("nan"))) for k, _, f in COLUMNS]
        cells.append("yes" if meets(r) else "**no**")
        if compare:
            o = compare.get(r["object"])
            if o:
                cells += [f"{_num(r['chamfer_obs_pct']) / _num(o['chamfer_obs_pct']):.2f}",
                          f"{_num(r['normal_deg']) / _num(o['normal_deg']):.2f}"]  # fmt: skip
            else:
                cells += ["—", "—"]
        lines.append("| " + " | ".join(cells) + " |")
    if rows:
        ch = np.median([_num(r["chamfer_obs_pct"]) for r in rows])
        ne = np.median([_num(r["normal_deg"]) for r in rows])
        lines.append(
            f"\nMedian object: {ch:.3f} % (observed) / {ne:.2f}°; "
            f"{sum(meets(r) for r in rows)} of {len(rows)} meet 0.15 % / 5°."
        )
    for name, why in skipped.items():
        lines.append(f"\nSkipped {name}: {why}.")
    text = "\n".join(lines) + "\n"
    atomic_write_text(out / "suite.md", text)
    buf = io.StringIO()
    keys = [k for k, _, _ in COLUMNS] + ["normal_median_deg", "steps", "train_cpu_min",
                                         "preset", "overrides", "date"]  # fmt: skip
    w = csv.DictWriter(buf, fieldnames=list(dict.fromkeys(keys)), extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({**r, "overrides": " ".join(r.get("overrides", []))})
    atomic_write_text(out / "suite.csv", buf.getvalue())
    return text


def write_figure(out: Path, rows: list[dict]) -> None:
    """Per-object bars (observed Chamfer, normal error, with the targets) over the
    signed-error renders of ``tpmvs evaluate`` (``eval/error_render.png``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not rows:
        return
    renders = [(r["object"], out / r["object"] / "eval" / "error_render.png") for r in rows]
    renders = [(n, p) for n, p in renders if p.is_file()]
    ncol = 4
    nrow = (len(renders) + ncol - 1) // ncol
    fig = plt.figure(figsize=(16, 4.5 + 2.6 * nrow))
    gs = fig.add_gridspec(1 + nrow, ncol, height_ratios=[1.6] + [1.0] * nrow)
    names = [r["object"] for r in rows]
    x = np.arange(len(rows))
    for j, (key, target, label) in enumerate(
        (
            ("chamfer_obs_pct", TARGET_CHAMFER_PCT, "Chamfer, observed surface (% of diagonal)"),
            ("normal_deg", TARGET_NORMAL_DEG, "mean normal error (°)"),
        )
    ):
        ax = fig.add_subplot(gs[0, 2 * j : 2 * j + 2])
        vals = [_num(r[key]) for r in rows]
        colors = ["tab:green" if v <= target else "tab:red" for v in vals]
        ax.bar(x, vals, color=colors)
        if key == "chamfer_obs_pct":
            ax.plot(x, [_num(r["chamfer_pct"]) for r in rows], "k_", ms=14, label="whole surface")
            ax.legend(loc="upper left", fontsize=8)
        ax.axhline(target, color="k", ls="--", lw=1)
        ax.set_xticks(x, names, rotation=45, ha="right", fontsize=8)
        ax.set_title(label, fontsize=10)
    for i, (name, path) in enumerate(renders):
        ax = fig.add_subplot(gs[1 + i // ncol, i % ncol])
        ax.imshow(plt.imread(path))
        ax.set_title(name, fontsize=9)
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(out / "suite.png", dpi=90)
    plt.close(fig)


def gather(out: Path, objects: list[str]) -> list[dict]:
    rows = []
    for name in objects:
        p = out / name / "row.json"
        if p.is_file():
            rows.append(json.loads(p.read_text()))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="fast", help="reconstruction preset (default: fast)")
    ap.add_argument("--objects", nargs="+", default=None, help="objects to run (default: all)")
    ap.add_argument(
        "--set", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
        help="config overrides; repeatable, several per flag (--set a=1 b=2 --set c=3)",
    )  # fmt: skip
    ap.add_argument("--views", type=int, default=24, help="views per scene (default: 24)")
    ap.add_argument(
        "--elevations", type=float, nargs="+", default=[20.0],
        help="camera ring elevations, degrees; the views are split over them (default: 20)",
    )  # fmt: skip
    ap.add_argument(
        "--size", type=int, nargs=2, default=[320, 256], metavar=("W", "H"),
        help="sensor size in pixels (default: 320 256); the object fills the same share "
        "of the frame, so 640 512 doubles its size in pixels",
    )  # fmt: skip
    ap.add_argument(
        "--subpixels", type=int, default=1,
        help="rays per pixel side of the simulated thermal views (default: 1): 3 gives "
        "silhouette pixels that mix object and room, as a real lens's blur does",
    )  # fmt: skip
    ap.add_argument(
        "--average", type=int, default=1,
        help="frames averaged per polarizer image of the simulated views (default: 1); "
        "16 divides the noise by 4",
    )  # fmt: skip
    ap.add_argument(
        "--masks", type=_mask_choice, default="gt",
        help="masks to train on: the simulator's (gt, default), or thresholds of s0 as a "
        "capture makes them: thermal (thermal_mask's defaults), level=X (the same, cut "
        "at X), otsu (its rule until 2026-12-21: Otsu's cut, opening and closing of "
        "radius 2, every hole filled)",
    )  # fmt: skip
    ap.add_argument(
        "--mosaic", choices=("superpixel", "centred"), default=None,
        help="a single-shot mosaic camera instead of the rotating polarizer: 2x --size "
        "raw pixels (IMX250MZR layout), demosaiced to --size by super-pixels or centred "
        "super-pixels (tpmvs.polarimetry.mosaic.demosaic)",
    )  # fmt: skip
    ap.add_argument(
        "--raw-meshes", action="store_true",
        help="simulate mesh files as they are (no smoothing of coarse meshes; "
        "tpmvs.simulate.load_object's max_edge_px=None)",
    )  # fmt: skip
    ap.add_argument("--out", default="/tmp/tpmvs-suite/fast", help="results folder")
    ap.add_argument("--cache", default="/tmp/tpmvs-suite/scenes", help="simulated scenes")
    ap.add_argument("--meshes", default=str(MESHES), help="folder of the shared meshes")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads (default: 1)")
    ap.add_argument("--redo", action="store_true", help="run objects that already have a row")
    ap.add_argument("--table-only", action="store_true", help="only rebuild table and figure")
    ap.add_argument(
        "--eval-only", action="store_true", help="re-evaluate the meshes in OUT, no training"
    )
    ap.add_argument("--compare", default=None, help="another suite OUT: add ratio columns")
    ap.add_argument(
        "--from-run",
        default=None,
        help="another suite OUT: mesh its trained fields again with this run's --set "
        "mesh options (component_share, mesh_resolution), no training",
    )
    args = ap.parse_args(argv)

    out, cache = Path(args.out), Path(args.cache)
    out.mkdir(parents=True, exist_ok=True)
    objects = args.objects or list(all_objects())
    unknown = sorted(set(objects) - set(all_objects()))
    if unknown:
        ap.error(f"unknown objects {unknown}; known: {list(all_objects())}")
    skipped = {}
    for name in objects:
        src, why = source(name, Path(args.meshes))
        if src is None:
            skipped[name] = why
            print(f"skip {name}: {why}", flush=True)
            continue
        row_path = out / name / "row.json"
        if args.table_only or (row_path.is_file() and not args.redo and not args.eval_only):
            continue
        scene_dir = scene_for(
            name, src, cache, args.views, args.elevations,
            None if args.raw_meshes else 2.0, tuple(args.size), args.subpixels, args.average,
            args.mosaic is not None,
        )  # fmt: skip
        if args.mosaic:
            scene_dir = demosaiced_scene(scene_dir, args.mosaic)
        scene_dir = masked_scene(scene_dir, args.masks)
        if args.eval_only:
            if row_path.is_file():
                reevaluate(name, scene_dir, out / name)
            continue
        row = run_object(name, scene_dir, out / name, args)
        print(f"{name}: {row['chamfer_pct']:.3f} % ({row['chamfer_obs_pct']:.3f} % observed) / "
              f"{row['normal_deg']:.2f}° in {row['cpu_min']:.2f} CPU min", flush=True)  # fmt: skip
    order = list(all_objects())
    rows = sorted(gather(out, objects if not args.table_only else order),
                  key=lambda r: order.index(r["object"]))  # fmt: skip
    compare = None
    if args.compare:
        compare = {r["object"]: r for r in gather(Path(args.compare), order)}
    print(write_table(out, rows, skipped, compare))
    write_figure(out, rows)
    return 0


def reevaluate(name: str, scene_dir: Path, out: Path) -> None:
    """Evaluate the mesh already in ``out`` again and refresh its row's metrics."""
    from tpmvs._atomic import atomic_write_json
    from tpmvs.evaluate import evaluate_run

    row = json.loads((out / "row.json").read_text())
    m = evaluate_run(out, scene_dir, error_maps=False, progress=False)
    reg = m.get("regions", {})
    row.update(
        chamfer_pct=100 * m["chamfer_rel"],
        chamfer_obs_pct=100 * reg.get("chamfer_observed_rel", float("nan")),
        normal_deg=m["normal_mae_deg"],
        normal_median_deg=m["normal_median_deg"],
        coverage=m["coverage"],
        fscore=m["fscore"],
        unobserved_share=reg.get("unobserved_share", float("nan")),
        thin_recall=reg.get("thin_recall", float("nan")),
        worst_band_recall=worst_band_recall(reg),
    )
    atomic_write_json(out / "row.json", row)
    print(f"{name}: re-evaluated", flush=True)


if __name__ == "__main__":
    sys.exit(main())
