"""``run_benchmark``: the paper's comparison, objects × methods, in one call.

For each object a scene is simulated (thermal, plus visible polarization from
Mitsuba with the object's material), each method is trained with the same
budget (steps, pixels per step, seed) on its modality — ``tpmvs`` and ``idr`` on
thermal, ``mvas`` on visible — and evaluated on the thermal ground-truth views.
Writes ``OUT/results.csv``, ``OUT/table.md``, ``OUT/figure.png`` and
``OUT/benchmark.json``; scenes go to ``OUT/scenes/<object>``, runs to
``OUT/runs/<object>/<method>``.
"""

from __future__ import annotations

import csv
import io
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from tpmvs._atomic import atomic_write_text
from tpmvs._lock import locks_folder
from tpmvs.errors import InputError
from tpmvs.evaluate.report import write_json

METHOD_MODALITY = {"tpmvs": "thermal", "mvas": "visible", "idr": "thermal"}
"""The modality each method of the paper's comparison reads."""

SHARED_MESHES = Path(__file__).resolve().parents[3].parent / "shared" / "data" / "meshes"


@dataclass(frozen=True)
class BenchObject:
    """One object of the comparison.

    Attributes:
        name: label in tables and folder names.
        source: built-in name or mesh file.
        material: visible material (``tpmvs.simulate.mitsuba_frame.MATERIALS``).
        what: a few words for the table (e.g. "glazed ceramic").
        up: up axis of a mesh file (``"y"`` for the shared OBJs).
    """

    name: str
    source: str
    material: str
    what: str = ""
    up: str = "y"


OBJECTS: dict[str, BenchObject] = {
    "vase": BenchObject("vase", "vase", "ceramic", "glazed ceramic vase (built-in)"),
    "bottle": BenchObject("bottle", "bottle", "glass", "clear glass bottle (built-in)"),
    "tumbler": BenchObject("tumbler", "tumbler", "black_plastic", "black plastic tumbler"),
    "sphere": BenchObject("sphere", "sphere", "plastic", "grey plastic sphere"),
    "spot": BenchObject("spot", str(SHARED_MESHES / "spot.obj"), "ceramic", "glazed ceramic cow"),
    "penguin": BenchObject(
        "penguin", str(SHARED_MESHES / "penguin.obj"), "glass", "glass figurine"
    ),
    "bunny": BenchObject("bunny", str(SHARED_MESHES / "bunny.obj"), "ceramic", "ceramic bunny"),
}
"""Known objects; ``name:material`` on the command line overrides the material."""


@dataclass
class BenchPreset:
    """Sizes of one benchmark budget (simulation, training, evaluation)."""

    views: int
    """Turntable views (thermal and visible)."""
    thermal_size: tuple[int, int]
    """Thermal image (width, height)."""
    thermal_pitch_um: float
    """Thermal pixel pitch (a binned Boson 320 for smaller images)."""
    visible_size: tuple[int, int]
    """Visible image (width, height)."""
    visible_spp: int
    """Mitsuba samples per pixel."""
    train: str
    """Base training preset of ``tpmvs.recon.config.PRESETS``."""
    train_overrides: dict[str, Any] = field(default_factory=dict)
    """Fields of the training config changed for every method alike."""
    eval_points: int = 50_000
    """Surface samples per mesh for the Chamfer distance."""


BENCH_PRESETS: dict[str, BenchPreset] = {
    "tiny": BenchPreset(
        4,
        (48, 40),
        96.0,
        (64, 52),
        4,
        "small",
        {
            "epochs": 1,
            "steps_per_epoch": 3,
            "batch_pixels": 128,
            "eikonal_points": 64,
            "mesh_resolution": 32,
        },
        2000,
    ),
    "cpu": BenchPreset(
        12,
        (160, 128),
        24.0,
        (306, 256),
        16,
        "small",
        {"epochs": 12, "steps_per_epoch": 20, "mesh_resolution": 128},
        30_000,
    ),
    "fast": BenchPreset(
        24, (320, 256), 12.0, (306, 256), 16, "fast", {"tsc_weighting": "none"}, 50_000
    ),
    "paper": BenchPreset(24, (320, 256), 12.0, (612, 512), 64, "paper", {}, 50_000),
}
"""``tiny``: the test's few steps; ``cpu``: a laptop budget with the ``small`` MLP;
``fast``: the paper's 24 views 320×256 trained with the ``fast`` preset (its grid
field, unweighted TSC so that tpmvs and MVAS share the paper's loss); ``paper``:
SPEC §4."""


def parse_object(spec: str) -> BenchObject:
    """``name``, ``name:material``, ``path/to/mesh.obj`` or ``path:material``.

    Raises:
        InputError: for an unknown name or a mesh file that does not exist (the
            shared meshes need ``../shared/data/meshes`` beside the repository).
    """
    name, _, material = spec.partition(":")
    if name in OBJECTS:
        obj = OBJECTS[name]
    elif Path(name).suffix:
        obj = BenchObject(Path(name).stem, name, "plastic", Path(name).name)
    else:
        raise InputError("objects", f"unknown object {name!r}; known: {sorted(OBJECTS)} or a path")
    if Path(obj.source).suffix and not Path(obj.source).is_file():
        raise InputError("objects", f"{name}: mesh file {obj.source} not found")
    return BenchObject(obj.name, obj.source, material or obj.material, obj.what, obj.up)


def sim_config(
    preset: BenchPreset, obj: BenchObject, seed: int, overrides: dict[str, Any] | None = None
):
    """The :class:`~tpmvs.simulate.SimConfig` of one object's scene (``overrides``:
    SimConfig fields changed, e.g. ``{"netd_K": 0.0}`` for an ablation)."""
    import dataclasses

    from tpmvs.simulate import Sensor, SimConfig

    w, h = preset.thermal_size
    eta = (1.5, 1.5) if obj.source == "tumbler" else 1.5
    cfg = SimConfig(
        n_views=preset.views,
        sensor=Sensor(w, h, preset.thermal_pitch_um),
        eta=eta,
        visible=True,
        material=obj.material,
        visible_size=preset.visible_size,
        visible_spp=preset.visible_spp,
        seed=seed,
    )
    return dataclasses.replace(cfg, **(overrides or {}))


def train_config(preset: BenchPreset, method: str, seed: int, overrides: dict[str, Any]):
    """The training config of ``method``: the preset's, identical for all methods
    except ``method`` and ``modality``."""
    from tpmvs.recon.config import preset as train_preset

    cfg = train_preset(preset.train).replace(**{**preset.train_overrides, **overrides})
    return cfg.replace(
        method=method,
        modality=METHOD_MODALITY[method],
        seed=seed,
        progress=False,
        normal_maps=False,
    )


def _simulate(obj: BenchObject, path: Path, preset: BenchPreset, seed: int, resume: bool,
              sim_overrides: dict[str, Any]):  # fmt: skip
    from tpmvs.data.io import load_scene
    from tpmvs.simulate import load_object, simulate_scene

    if not (resume and (path / "scene.json").is_file()):
        mesh = (
            load_object(obj.source, up=obj.up)
            if Path(obj.source).suffix
            else load_object(obj.source)
        )
        simulate_scene(mesh, path, sim_config(preset, obj, seed, sim_overrides), progress=False)
    return load_scene(path)


def _simulate_only(obj: BenchObject, path: Path, preset: BenchPreset, seed: int, resume: bool,
                   sim_overrides: dict[str, Any]) -> str:  # fmt: skip
    """Simulate one scene folder (a Ray task of ``run_benchmark``); returns its path."""
    _simulate(obj, path, preset, seed, resume, sim_overrides)
    return str(path)


def _row(obj: BenchObject, method: str, cfg: Any, m: dict[str, Any], train_s: float) -> dict:
    keys = (
        "chamfer",
        "chamfer_rel",
        "accuracy",
        "completeness",
        "precision",
        "recall",
        "fscore",
        "threshold",
        "normal_mae_deg",
        "normal_median_deg",
        "coverage",
    )
    return {
        "object": obj.name,
        "material": obj.material,
        "method": method,
        "modality": cfg.modality,
        "steps": cfg.epochs * (cfg.steps_per_epoch or 0),
        "batch_pixels": cfg.batch_pixels,
        **{k: m.get(k) for k in keys},
        "icp_rotation_deg": m["alignment"]["rotation_deg"],
        "train_s": round(train_s, 1),
        "eval_s": round(m["seconds"], 1),
    }


def _cell(obj: BenchObject, method: str, bp: BenchPreset, seed: int, overrides: dict, out: Path):
    """The grid cell of one (object, method): run folder ``OUT/runs/<object>/<method>``."""
    from tpmvs.executor import Cell

    cfg = train_config(bp, method, seed, overrides)
    return Cell(f"{obj.name}/{method}", str((out / "scenes" / obj.name).resolve()),
                str((out / "runs" / obj.name / method).resolve()), cfg.to_dict(),
                {"object": obj.name, "method": method}, eval_points=bp.eval_points,
                eval_seed=seed)  # fmt: skip


def _record_row(obj: BenchObject, method: str, cfg: Any, rec: dict, run_dir: Path) -> dict:
    """The table row of a cell: its metrics when done, NaN and the error when not."""
    from tpmvs._safe_json import read_json

    nan = float("nan")
    if rec["status"] == "done":
        m = read_json(run_dir / "metrics.json")
        train_s = float(m.get("train_s", rec.get("train_s", nan)))
    else:
        m, train_s = {"alignment": {"rotation_deg": nan}, "seconds": nan}, nan
    row = _row(obj, method, cfg, m, train_s)
    for k, v in row.items():
        row[k] = nan if v is None else v
    return {**row, "status": rec["status"], "attempts": rec.get("attempt"),
            "error": rec.get("error") or ""}  # fmt: skip


@locks_folder("out")
def run_benchmark(
    objects: list[str],
    methods: list[str],
    out: str | Path,
    preset: str = "cpu",
    seed: int = 0,
    overrides: dict[str, Any] | None = None,
    sim_overrides: dict[str, Any] | None = None,
    resume: bool = False,
    figure: bool = True,
    log: Any = print,
    executor: str = "local",
    retries: int = 1,
    progress: bool = False,
    executor_options: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """Simulate, reconstruct and evaluate every object with every method.

    Args:
        objects: object specs (see :func:`parse_object`).
        methods: among ``tpmvs``, ``mvas``, ``idr``.
        out: output folder.
        preset: ``tiny``, ``cpu`` or ``paper`` (:data:`BENCH_PRESETS`).
        seed: simulation and training seed (the same for every method).
        overrides: training-config fields changed for all methods (e.g.
            ``{"epochs": 5}``).
        sim_overrides: :class:`~tpmvs.simulate.SimConfig` fields changed for all
            scenes (e.g. ``{"netd_K": 0.0}``).
        resume: reuse scenes and finished runs (``cell.json`` done) found in ``out``.
        figure: draw ``OUT/figure.png``.
        log: called with one progress line per step.
        executor: ``local`` or ``ray`` (:func:`tpmvs.executor.run_grid`); every
            (object, method) cell is one task, scenes are simulated here first.
        retries: extra attempts of a failing cell; after them it is a row with
            ``status`` ``failed`` and its one-line ``error`` (the grid goes on).
        progress: show the bar over cells.
        executor_options: more :func:`~tpmvs.executor.run_grid` arguments
            (``address``, ``workers``, ``cpus_per_cell``, ``gpus_per_cell``).

    Returns:
        One row per (object, method), as written to ``results.csv``.
    """
    from tpmvs.evaluate.figure import comparison_figure, results_table
    from tpmvs.executor import run_grid

    if preset not in BENCH_PRESETS:
        raise InputError(
            "preset", f"unknown benchmark preset {preset!r}; use {sorted(BENCH_PRESETS)}"
        )
    bad = [m for m in methods if m not in METHOD_MODALITY]
    if bad or not methods:
        raise InputError("methods", f"unknown {bad}; use some of {sorted(METHOD_MODALITY)}")
    objs = [parse_object(s) for s in objects]
    if not objs:
        raise InputError("objects", "give at least one object")
    bp, out = BENCH_PRESETS[preset], Path(out)
    overrides = dict(overrides or {})
    opts = dict(executor_options or {})
    on_ray = executor == "ray"
    if on_ray:  # one cluster for the scenes and the cells
        from tpmvs.executor.ray_cluster import import_ray, init_ray, local_cpus, map_on_ray

        started = init_ray(opts.get("address"), local_cpus(opts.get("address"), opts.get(
            "workers"), opts.get("cpus_per_cell", 1)))  # fmt: skip
    try:
        if on_ray:
            t0 = time.perf_counter()
            map_on_ray(_simulate_only, [(o, (out / "scenes" / o.name).resolve(), bp, seed, resume,
                                         sim_overrides or {}) for o in objs])  # fmt: skip
            log(f"{len(objs)} scenes on Ray in {time.perf_counter() - t0:.0f} s")
        scenes, cells = {}, []
        for obj in objs:
            t0 = time.perf_counter()
            scene = _simulate(obj, out / "scenes" / obj.name, bp, seed, resume or on_ray,
                              sim_overrides or {})  # fmt: skip
            scenes[obj.name] = scene
            log(f"[{obj.name}] scene ({obj.material}) in {time.perf_counter() - t0:.0f} s")
            cells += [_cell(obj, method, bp, seed, overrides, out) for method in methods]
        records = run_grid(cells, executor, resume=resume, retries=retries, log=log,
                           progress=progress, **opts)  # fmt: skip
    finally:
        if on_ray and started:
            import_ray().shutdown()
    rows, by_name = [], {o.name: o for o in objs}
    for cell, rec in zip(cells, records):
        obj, method = by_name[cell.labels["object"]], cell.labels["method"]
        rows.append(_record_row(obj, method, train_config(bp, method, seed, overrides), rec,
                                Path(cell.run_dir)))  # fmt: skip
        r = rows[-1]
        if r["status"] == "done":
            log(f"[{obj.name}] {method}: chamfer {r['chamfer']:.4g} m, normal MAE "
                f"{r['normal_mae_deg']:.2f} deg, F {r['fscore']:.3f}, "
                f"train {r['train_s']:.0f} s")  # fmt: skip
        else:
            log(f"[{obj.name}] {method}: {r['status']}: {r['error']}")
    _write_csv(out / "results.csv", rows)
    _write_text(out / "table.md", results_table(rows))
    write_json(
        out / "benchmark.json",
        {
            "objects": [asdict(o) for o in objs],
            "methods": methods,
            "preset": preset,
            "bench_preset": asdict(bp),
            "overrides": overrides,
            "sim_overrides": sim_overrides or {},
            "seed": seed,
            "train_config": train_config(bp, methods[0], seed, overrides).to_dict(),
        },
    )
    if figure:
        done = [r for r in rows if r["status"] == "done"]
        comparison_figure(done, scenes, out, out / "figure.png")
    return rows


def _write_text(path: Path, text: str) -> None:
    atomic_write_text(path, text)


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    path.parent.mkdir(parents=True, exist_ok=True)
    _write_text(path, buf.getvalue())
