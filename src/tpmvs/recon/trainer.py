"""``reconstruct(scene, out_dir, config)``: fit an SDF to one modality of a scene.

Writes ``OUT/config.json`` (the resolved config), ``OUT/checkpoints/latest.pt``
(every ``checkpoint_minutes``, at the end and on Ctrl-C), ``OUT/mesh.ply`` in
world units and ``OUT/normals/`` (normal maps of every view, AoLP comparison).
"""

from __future__ import annotations

import copy
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from tpmvs._atomic import atomic_write_json
from tpmvs._lock import locks_folder
from tpmvs._provenance import environment
from tpmvs.data.types import Scene
from tpmvs.errors import InputError, TpmvsError
from tpmvs.fields import SDFField, make_field
from tpmvs.recon.averaging import ParameterAverage, check_average_options
from tpmvs.recon.checkpoint import Snapshot, atomic_write_bytes, load_checkpoint, save_checkpoint
from tpmvs.recon.config import TrainConfig
from tpmvs.recon.mesh import extract_mesh, write_mesh
from tpmvs.recon.methods import Method, make_method
from tpmvs.recon.outputs import write_normal_maps
from tpmvs.recon.sampling import PixelSampler, mask_edges
from tpmvs.recon.step import training_losses
from tpmvs.recon.threads import governor_for, set_cpu_threads
from tpmvs.recon.validate import validate_modality
from tpmvs.render.normal_maps import render_normal_maps
from tpmvs.render.views import ViewSet, mask_band, sphere_footprint


@dataclass
class ReconResult:
    """What :func:`reconstruct` produced (``wall_s``: whole call; ``train_s``:
    training only, without callbacks and mesh extraction)."""

    out_dir: Path
    mesh_path: Path | None
    config_path: Path
    checkpoint_path: Path
    field: SDFField
    steps: int
    wall_s: float
    history: list[dict[str, float]] = field(default_factory=list)
    rollbacks: int = 0
    train_s: float = 0.0
    confidence: dict | None = None
    """``confidence.json``'s summary (:mod:`tpmvs.recon.confidence`), None if not written."""


class SurfaceWatch:
    """Notices a run that has lost its surface (no in-mask ray hits it).

    ``update(hits, step)`` returns a warning the first time ``hits`` (the share
    of in-mask rays that hit the zero level set) has stayed below ``threshold``
    for ``patience`` consecutive iterations, and None otherwise.
    """

    def __init__(self, patience: int = 5, threshold: float = 0.01) -> None:
        self.patience, self.threshold = patience, threshold
        self.run_length, self.warned = 0, False

    def update(self, hits: float, step: int) -> str | None:
        self.run_length = self.run_length + 1 if hits < self.threshold else 0
        if self.warned or self.run_length < self.patience:
            return None
        self.warned = True
        return (
            f"warning: at iteration {step} no ray inside the masks has hit the surface for "
            f"{self.run_length} iterations: the field has diverged or collapsed. If it does not "
            "recover, try --set lr=1e-4 or --set surface_points=detached "
            "(docs/reconstruction.md)"
        )


def resolve_device(name: str) -> torch.device:
    """``auto`` -> CUDA if available else CPU; otherwise ``torch.device(name)``."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(name)
    except RuntimeError as e:
        raise InputError("device", f"not a torch device: {name!r}") from e
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise InputError("device", "cuda requested but torch sees no CUDA device")
    return dev


def sampling_domain(views: ViewSet, cfg: TrainConfig) -> torch.Tensor | None:
    """``(V, H, W)`` bool domain of the uniform pixel share (None: whole images)."""
    if cfg.sample_domain == "sphere":
        return sphere_footprint(views)
    if cfg.sample_domain == "band":
        return mask_band(views, cfg.band_px)
    if cfg.sample_domain != "image":
        raise InputError(
            "sample_domain", f"use 'image', 'sphere' or 'band', got {cfg.sample_domain!r}"
        )
    return None


def planned_steps(scene: Scene, cfg: TrainConfig) -> int:
    """Iterations a run of ``cfg`` on ``scene`` will make (``epochs × steps_per_epoch``)."""
    if cfg.steps_per_epoch:
        return cfg.epochs * cfg.steps_per_epoch
    views = ViewSet.from_modality(scene.modality(cfg.modality), torch.device("cpu"))
    sampler = PixelSampler(
        views.masks, cfg.pixel_sampling, cfg.mask_fraction, cfg.seed, sampling_domain(views, cfg)
    )
    return cfg.epochs * sampler.steps_per_pass(cfg.batch_pixels)


GRID_HASH_LOG2 = 21
"""Rows of a hashed level when :func:`fit_grid_to_pixels` refines the grid: 2^21 is a
dense 128³ level's size (grooved: 0.183 % at 256³, 0.254 % with 2^19, 0.196 % dense)."""


def pixel_footprint(views: ViewSet) -> float:
    """The median over views of one pixel's width at the origin, normalised units."""
    return float((views.centers.norm(dim=1) / views.K[:, 0, 0]).median())


def fit_grid_to_pixels(fcfg, views: ViewSet, cell_px: float | None) -> dict | None:
    """Refine a grid field's ``max_res`` (in ``fcfg.grid_options``, in place) until its
    finest cell is at most ``cell_px`` pixels wide at the object (``TrainConfig.
    grid_cell_px``). Returns what it chose (for ``config.json``), None when it does
    nothing (no rule, or a field that is not a grid)."""
    if cell_px is None:
        return None
    number = isinstance(cell_px, (int, float)) and not isinstance(cell_px, bool)
    if not (number and 0 < cell_px < float("inf")):
        raise InputError("grid_cell_px", f"must be null or pixels > 0, got {cell_px!r}")
    if fcfg.kind != "grid":
        return None
    from tpmvs.fields.grid import grid_config

    grid = grid_config(fcfg)  # names an unknown or bad option
    opts = dict(fcfg.grid_options or {})
    px = pixel_footprint(views)
    res = grid.max_res
    while 2 * grid.bound / (res - 1) > cell_px * px and res < 1024:
        res *= 2
    chosen = {"pixel": px, "max_res": res, "hash_log2": grid.hash_log2}
    if res != grid.max_res:
        opts["max_res"] = res
        if "hash_log2" not in opts and res**3 > 2**GRID_HASH_LOG2:
            opts["hash_log2"] = chosen["hash_log2"] = GRID_HASH_LOG2
        fcfg.grid_options = opts
    chosen["cell_px"] = 2 * grid.bound / (res - 1) / px
    return chosen


class Run:
    """State of one training run (field, method, optimiser, sampler)."""

    def __init__(self, scene: Scene, cfg: TrainConfig, device: torch.device) -> None:
        self.cfg = cfg
        self.modality = scene.modality(cfg.modality)
        self.method: Method = make_method(cfg.method)
        validate_modality(self.modality, scene.root, needs_aolp=self.method.needs_visibility)
        torch.manual_seed(cfg.seed)
        self.views = ViewSet.from_modality(self.modality, device)
        fcfg = copy.deepcopy(cfg.field)
        fcfg.feature_dim = max(fcfg.feature_dim, self.method.feature_dim)
        self.resolved_grid = fit_grid_to_pixels(fcfg, self.views, cfg.grid_cell_px)
        self.field = make_field(fcfg).to(device)
        if getattr(self.field, "needs_base", False):  # init="hull": the masks' visual hull
            from tpmvs.recon.hull import hull_sdf_grid

            c = self.field.cfg
            self.field.set_base(
                hull_sdf_grid(self.views, c.init_res, c.bound, margin_px=c.hull_margin_px)
            )
        self.method.prepare(self.modality, self.views, cfg)
        self.extras = nn.ModuleDict(self.method.extra_modules()).to(device)
        self.modules = {"field": self.field, "extras": self.extras}
        params = list(self.field.parameters()) + list(self.extras.parameters())
        self.optim = torch.optim.Adam(params, lr=cfg.lr)
        self.sampler = PixelSampler(
            self.views.masks,
            cfg.pixel_sampling,
            cfg.mask_fraction,
            cfg.seed,
            sampling_domain(self.views, cfg),
        )
        if cfg.edge_fraction > 0:
            self.sampler.set_edges(mask_edges(self.views.masks, cfg.edge_px), cfg.edge_fraction)
        self.steps_per_epoch = cfg.steps_per_epoch or self.sampler.steps_per_pass(cfg.batch_pixels)
        self.total_steps = cfg.epochs * self.steps_per_epoch
        self.step = 0
        check_average_options(cfg.average_from, cfg.average_decay)
        self.average = None
        if cfg.average_from is not None:  # steps done >= start: the last (1-share) of them
            start = max(1, int(np.ceil(cfg.average_from * self.total_steps)))
            self.average = ParameterAverage(start, cfg.average_decay)
        self.depth_vis = None
        if self.method.needs_visibility and cfg.visibility == "depth":
            from tpmvs.render.depth_visibility import DepthVisibility

            self.depth_vis = DepthVisibility(
                self.views, every=cfg.depth_every, factor=cfg.depth_factor, trace_cfg=cfg.trace
            )
        elif cfg.visibility not in ("trace", "depth"):
            raise InputError("visibility", f"use 'trace' or 'depth', got {cfg.visibility!r}")
        self.focus = cfg.residual_fraction > 0 and hasattr(self.method, "point_residuals")
        for name in ("residual_fraction", "residual_from"):
            if not 0 <= getattr(cfg, name) < 1:
                raise InputError(name, f"must be a share in [0, 1), got {getattr(cfg, name)!r}")
        if cfg.residual_fraction > 0 and cfg.visibility != "depth":
            raise InputError(
                "residual_fraction", "rescores pixels at the depth-map refreshes: "
                "it needs visibility='depth'"
            )  # fmt: skip
        if self.focus:  # the shares add up (checked before any training)
            self.sampler.set_focus(torch.zeros(self.views.masks.shape), cfg.residual_fraction)
        self.carve, self.carve_report = None, None
        self.confidence = None  # the confidence map's summary, once written
        for name in (
            "lambda_carve", "lambda_points", "points_until", "points_fade", "carve_ref_points",
            "carve_occluded_deg", "points_deadzone_px", "carve_mask_level", "carve_min_sep_deg",
            "points_floor", "carve_hull_px",
        ):  # fmt: skip
            if not getattr(cfg, name) >= 0:
                raise InputError(name, f"must be >= 0, got {getattr(cfg, name)!r}")
        if not cfg.points_floor <= 1:
            raise InputError("points_floor", f"must be a share in [0, 1], got {cfg.points_floor!r}")
        if not cfg.carve_mask_level < 1:
            raise InputError("carve_mask_level", f"must be in [0, 1), got {cfg.carve_mask_level!r}")
        hull_px = cfg.mesh_hull_px
        number = isinstance(hull_px, (int, float)) and not isinstance(hull_px, bool)
        if hull_px is not None and not (number and 0 <= hull_px < float("inf")):
            raise InputError("mesh_hull_px", f"must be null or pixels >= 0, got {hull_px!r}")
        level = cfg.mesh_hull_level
        number = isinstance(level, (int, float)) and not isinstance(level, bool)
        if level is not None and not (number and 0 < level <= 1):
            why = f"must be null or a share of the contrast in (0, 1], got {level!r}"
            raise InputError("mesh_hull_level", why)
        for name, low in (("carve_neighbours", 3), ("carve_free_views", 0)):
            v = getattr(cfg, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= low):
                raise InputError(name, f"must be an integer >= {low}, got {v!r}")
        carve = cfg.lambda_carve > 0 or cfg.lambda_points > 0
        if carve and (cfg.method != "tpmvs" or self.modality.name != "thermal"):
            # the sweep reads the DoLP as thermal emission's: a part of the thermal TSC
            # method, not of the baselines that `tpmvs benchmark` runs with the same preset
            carve = False
            self.carve_report = {
                "skipped": True,
                "reason": f"lambda_carve/lambda_points belong to method 'tpmvs' on thermal "
                f"images; method {cfg.method!r} on {self.modality.name!r} runs without them",
            }
        if carve and self.modality.stokes is None:  # AoLP maps only: no DoLP, no depth
            carve = False
            msg = (
                "lambda_carve/lambda_points skipped: the scene has AoLP maps only; "
                "depth from polarization needs Stokes images (the DoLP)"
            )
            self.carve_report = {"skipped": True, "reason": msg, "warning": msg}
        if carve:  # depth from AoLP + DoLP (polsweep)
            from tpmvs.recon import polsweep

            aolp = self.method.aolp  # TSCMethod's, after any phase flips
            if not cfg.carve_margin_px >= 0 or cfg.carve_points < 1:
                raise InputError(
                    "carve_margin_px", "carve_margin_px must be >= 0 and carve_points >= 1"
                )
            self.carve, self.carve_report = polsweep.free_space(
                self.modality,
                self.views,
                aolp,
                polsweep.SweepConfig(
                    eta=cfg.carve_eta,
                    occluded_deg=cfg.carve_occluded_deg,
                    mask_level=cfg.carve_mask_level,
                    neighbours=cfg.carve_neighbours,
                    free_views=cfg.carve_free_views,
                    min_sep_deg=cfg.carve_min_sep_deg,
                    hull_px=cfg.carve_hull_px,
                ),
                cfg.carve_margin_px,
                cfg.seed,
            )
            n = int(self.carve_report.get("kept", 0))
            ref = cfg.carve_ref_points
            self.carve.weight = min(1.0, n / ref) if ref > 0 else 1.0
            self.carve_report["weight"] = self.carve.weight

    def state(self) -> dict:
        st = {
            "step": self.step,
            "modules": {k: m.state_dict() for k, m in self.modules.items()},
            "optim": self.optim.state_dict(),
            "sampler": self.sampler.state(),
            "torch_rng": torch.get_rng_state(),
            "config": self.cfg.to_dict(),
        }
        if self.average is not None:
            st["average"] = self.average.state()
        if self.depth_vis is not None and self.depth_vis.maps is not None:
            # the maps of the last refresh, so that a resumed run sees what this one saw
            maps = self.depth_vis.maps
            st["depth_maps"] = {
                "depth": maps.depth, "K": maps.K, "step": self.depth_vis.last_refresh
            }  # fmt: skip
        if self.sampler.focus is not None:
            st["focus"] = {"flat": self.sampler.focus, "cdf": self.sampler.focus_cdf}
        return st

    def load(self, st: dict) -> None:
        if st["config"]["field"] != self.cfg.to_dict()["field"]:
            raise InputError("resume", "the checkpoint's field config differs from this run's")
        for k, m in self.modules.items():
            m.load_state_dict(st["modules"][k])
        self.optim.load_state_dict(st["optim"])
        self.sampler.set_state(st["sampler"])
        torch.set_rng_state(st["torch_rng"])
        self.step = int(st["step"])
        if self.average is not None and "average" in st:
            self.average.load(st["average"])
        if self.depth_vis is not None and "depth_maps" in st:
            from tpmvs.render.depth_visibility import DepthMaps

            d, f = st["depth_maps"], self.cfg.depth_factor
            v, h, w = self.views.masks.shape
            if tuple(d["depth"].shape) == (v, -(-h // f), -(-w // f)):  # else: re-rendered
                self.depth_vis.maps = DepthMaps(depth=d["depth"], K=d["K"])
                self.depth_vis.last_refresh = int(d["step"])
        if self.focus and "focus" in st and self.depth_vis.maps is not None:
            flat, cdf = st["focus"]["flat"].cpu(), st["focus"]["cdf"].cpu()
            if flat.numel() == cdf.numel() and int(flat.max()) < self.views.masks.numel():
                self.sampler.focus, self.sampler.focus_cdf = flat, cdf
        if hasattr(self.field, "set_step"):  # not in the state dict: the last step's levels
            self.field.set_step(max(self.step - 1, 0))

    def lr_at(self, step: int) -> float:
        """Exponential decay to ``lr_final_factor`` after an optional linear warm-up."""
        warm = min(1.0, (step + 1) / self.cfg.lr_warmup_steps) if self.cfg.lr_warmup_steps else 1.0
        return warm * self.cfg.lr * self.cfg.lr_final_factor ** (step / max(self.total_steps, 1))

    def train_step(self) -> dict[str, float] | None:
        """One optimiser step; None if the loss or a gradient was not finite."""
        epoch = self.step // self.steps_per_epoch
        for g in self.optim.param_groups:
            g["lr"] = self.lr_at(self.step)
        if hasattr(self.field, "set_step"):  # coarse-to-fine fields (tpmvs.fields.grid)
            self.field.set_step(self.step)
        if hasattr(self.method, "set_progress"):  # phase=latent starts part-way
            self.method.set_progress(self.step / max(self.total_steps, 1))
        if self.depth_vis is not None:
            late = self.step >= self.cfg.residual_from * self.total_steps
            if self.depth_vis.maybe_refresh(self.field, self.step) and self.focus and late:
                from tpmvs.recon.focus import residual_map

                maps, factor = self.depth_vis.maps, self.cfg.depth_factor
                score = residual_map(
                    self.field, self.method, self.views, maps, factor, self.cfg.trace
                )
                self.sampler.set_focus(score, self.cfg.residual_fraction)
        self.optim.zero_grad(set_to_none=True)
        total, logs, _ = training_losses(
            self.field,
            self.method,
            self.views,
            self.sampler,
            self.cfg,
            epoch,
            self.depth_vis,
            self.carve,
            self.step,
            self.step / max(self.total_steps, 1),
        )
        if not torch.isfinite(total):
            return None
        total.backward()
        params = [p for grp in self.optim.param_groups for p in grp["params"] if p.grad is not None]
        if not all(bool(torch.isfinite(p.grad).all()) for p in params):
            return None
        self.optim.step()
        self.step += 1
        if self.average is not None:
            self.average.update(self.field, self.step)
        logs["epoch"] = epoch
        return logs


@locks_folder("out_dir")
def reconstruct(
    scene: Scene,
    out_dir: Path | str,
    config: TrainConfig,
    resume: bool = False,
    callback: Callable[[int, float, SDFField], None] | None = None,
) -> ReconResult:
    """Train ``config.method`` on ``scene`` and write the run folder ``out_dir``.

    Args:
        scene: a loaded scene (``tpmvs.data.io.load_scene``) or an in-memory one.
        out_dir: run folder (created).
        config: resolved :class:`TrainConfig`.
        resume: continue from ``out_dir/checkpoints/latest.pt``.
        callback: called as ``callback(step, train_seconds, field)`` after every
            logged step (benchmarks snapshot meshes there); its own time is not
            counted in ``train_seconds`` nor against ``max_minutes``.

    Returns:
        :class:`ReconResult`. On Ctrl-C a checkpoint is written, then
        ``KeyboardInterrupt`` propagates.

    Raises:
        SceneError / InputError: invalid scene or options, before any training.
    """
    t0 = time.monotonic()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    device = resolve_device(config.device)
    threads = set_cpu_threads(config.cpu_threads) if device.type == "cpu" else None
    governor = governor_for(config.cpu_threads) if device.type == "cpu" else None
    run = Run(scene, config, device)
    ckpt = out / "checkpoints" / "latest.pt"
    if resume:
        run.load(load_checkpoint(ckpt, device))
    resolved = {
        **config.to_dict(),
        "resolved_device": str(device),
        "environment": environment(device, config.seed),
        "resolved_cpu_threads": threads,
        "steps_per_epoch": run.steps_per_epoch,
        "total_steps": run.total_steps,
        "resolved_grid": run.resolved_grid,
    }
    report = getattr(run.method, "report", None)
    if report is not None:  # tpmvs.recon.phase: contrast with the room, phase
        resolved["phase_report"] = report
        for key in ("warning", "cold_warning", "dolp_warning"):
            if report.get(key):
                print(report[key], file=sys.stderr)
    if run.carve_report is not None:  # tpmvs.recon.polsweep: points swept and kept
        resolved["carve_report"] = run.carve_report
        if run.carve is not None:
            _write_points(out / "carve_points.ply", run.carve.points)
        if run.carve_report.get("warning"):
            print(run.carve_report["warning"], file=sys.stderr)
    atomic_write_bytes(out / "config.json", json.dumps(resolved, indent=2).encode())
    writer = _tensorboard(out) if config.tensorboard else None
    history, rollbacks = [], 0
    watch = SurfaceWatch()
    snap = Snapshot()
    snap.take(run.modules, run.optim)
    last_ckpt = time.monotonic()
    paused = [0.0]  # seconds spent in the callback

    def clock() -> float:
        return time.monotonic() - t0 - paused[0]

    bar = tqdm(
        total=run.total_steps,
        initial=run.step,
        desc="reconstruct",
        disable=not config.progress,
        dynamic_ncols=True,
    )
    try:
        while run.step < run.total_steps:
            if config.max_minutes is not None and clock() > 60 * config.max_minutes:
                break
            logs = run.train_step()
            if logs is None:
                rollbacks += 1
                if rollbacks > config.max_rollbacks or not snap.restore(run.modules, run.optim):
                    raise TpmvsError(f"training diverged (non-finite loss {rollbacks} times)")
                continue
            bar.update(1)
            if governor is not None:  # follows the free cores (tpmvs.recon.threads)
                governor.update()
            lost = watch.update(logs["hits"], run.step)
            if lost is not None:
                tqdm.write(lost, file=sys.stderr)
            if run.step % config.log_every == 0 or run.step == run.total_steps:
                logs["step"] = run.step
                logs["train_s"] = clock()
                logs["cpu_threads"] = torch.get_num_threads()
                if getattr(run.method, "flip_share", None) is not None:
                    logs["phase_flip"] = run.method.flip_share  # phase=latent
                history.append(logs)
                bar.set_postfix(
                    {k: f"{logs[k]:.3g}" for k in ("tsc", "silhouette", "eikonal") if k in logs}
                )
                if writer is not None:
                    for k, v in logs.items():
                        writer.add_scalar(f"train/{k}", v, run.step)
                snap.take(run.modules, run.optim)
                if callback is not None:
                    tc = time.monotonic()
                    callback(run.step, clock(), run.field)
                    paused[0] += time.monotonic() - tc
            if time.monotonic() - last_ckpt > 60 * config.checkpoint_minutes:
                save_checkpoint(ckpt, run.state())
                last_ckpt = time.monotonic()
    except KeyboardInterrupt:
        save_checkpoint(ckpt, run.state())
        raise
    finally:
        bar.close()
        if writer is not None:
            writer.close()
    train_s = clock()
    save_checkpoint(ckpt, run.state())
    atomic_write_bytes(out / "history.json", json.dumps(history).encode())
    mesh_path = _finish(run, out, config)
    return ReconResult(
        out_dir=out,
        mesh_path=mesh_path,
        config_path=out / "config.json",
        checkpoint_path=ckpt,
        field=run.field,
        steps=run.step,
        wall_s=time.monotonic() - t0,
        train_s=train_s,
        history=history,
        rollbacks=rollbacks,
        confidence=run.confidence,
    )


def _finish(run: Run, out: Path, config: TrainConfig) -> Path:
    run.field.eval()
    if run.average is not None and not run.average.copy_to(run.field):
        print(
            f"warning: average_from={config.average_from}: no step was averaged (the run "
            f"stopped at step {run.step}, before step {run.average.start}, or its checkpoint "
            "has no average with these settings); meshing the last step's field",
            file=sys.stderr,
        )
    clip = None
    if config.mesh_hull_px is not None:
        from tpmvs.recon.hull import grown_masks, hull_sdf, signed_distance_maps

        margin, views = float(config.mesh_hull_px), run.views
        masks, stokes = views.masks.cpu().numpy(), getattr(run.modality, "stokes", None)
        if config.mesh_hull_level is not None and stokes is not None:
            masks = grown_masks(masks, np.asarray(stokes)[..., 0], config.mesh_hull_level)
        maps = signed_distance_maps(views, masks)

        def clip(x: torch.Tensor) -> torch.Tensor:
            return hull_sdf(x.to(views.K), views, margin, maps)

    mesh = extract_mesh(
        run.field,
        run.modality.scale_mat,
        config.mesh_resolution,
        config.largest_component,
        progress=config.progress,
        component_share=config.component_share,
        silhouettes=(run.modality.cameras, run.modality.masks)
        if config.silhouette_components
        else None,
        clip=clip,
    )
    write_mesh(mesh, out / "mesh.ply")
    for name in ("confidence.ply", "confidence.png", "confidence.json"):
        (out / name).unlink(missing_ok=True)  # an earlier mesh's map would mislead
    if config.confidence_map:
        _write_confidence(run, out, mesh)
    if config.normal_maps:
        normals = render_normal_maps(run.field, run.views, config.trace, progress=config.progress)
        write_normal_maps(out / "normals", normals, run.modality)
    return out / "mesh.ply"


def _write_confidence(run: Run, out: Path, mesh) -> None:
    """``confidence.*`` (:mod:`tpmvs.recon.confidence`) of a thermal TSC run's mesh."""
    aolp = getattr(run.method, "aolp", None)
    thermal_tsc = run.cfg.method == "tpmvs" and run.modality.name == "thermal"
    if aolp is None or not thermal_tsc or len(mesh.faces) == 0:
        return
    from tpmvs.recon.confidence import vertex_confidence, write_confidence

    weights = getattr(run.method, "weights", None)
    if weights is None and run.modality.stokes is not None:
        from tpmvs.recon.methods import reliability_maps

        try:  # needs the image noise: images at 4+ angles, or reliability_noise
            weights = reliability_maps(
                run.modality, run.views, run.cfg.reliability_noise, run.cfg.mosaic_ifov
            )
        except InputError:
            weights = None  # every view that sees a vertex counts in full (sin²θ)
    conf = vertex_confidence(
        mesh,
        run.modality.cameras,
        np.asarray(run.modality.masks, bool),
        aolp.detach().cpu().numpy(),
        None if weights is None else weights.detach().cpu().numpy(),
    )
    summary = write_confidence(out, mesh, conf, run.modality.cameras)
    atomic_write_json(out / "confidence.json", summary)  # a NaN median is written as null
    run.confidence = summary


def _tensorboard(out: Path):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError as e:
        raise InputError(
            "tensorboard", "needs the tensorboard package: pip install 'tpmvs[tensorboard]'"
        ) from e
    return SummaryWriter(str(out / "tb"))


def _write_points(path: Path, points: np.ndarray) -> None:
    """The carve term's fused points (world coordinates) as a PLY point cloud."""
    import trimesh

    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:  # trimesh cannot write an empty cloud; a valid PLY with none
        data = b"ply\nformat ascii 1.0\nelement vertex 0\nproperty double x\n"
        data += b"property double y\nproperty double z\nend_header\n"
    else:
        data = trimesh.PointCloud(points).export(file_type="ply")
    atomic_write_bytes(path, data)


__all__ = ["ReconResult", "reconstruct", "resolve_device"]
