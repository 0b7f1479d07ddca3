"""One cell of a grid: reconstruct one scene with one config, evaluate, record.

A cell runs in a hidden staging folder beside its run folder and swaps it into
place when it ends, so that a run folder is always complete: it holds
``cell.json`` (the record: ``status`` ``done`` or ``failed``, the one-line
error, attempts, times, metrics), ``cell.log`` (everything the cell printed,
with the traceback of a failure) and, for a done cell, the reconstruction
(``mesh.ply``, ``config.json``, ...) and ``metrics.json`` when the scene has
ground truth. A cell whose process dies leaves only the staging folder, which
the next attempt discards. The driver reads the records from disk, never from
the workers.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tpmvs._atomic import atomic_write_json, atomic_write_text
from tpmvs._lock import folder_lock
from tpmvs._safe_json import read_json
from tpmvs.errors import TpmvsError

RECORD = "cell.json"
"""The record of a finished (done or failed) cell, in its run folder."""
LOG = "cell.log"
"""What the cell printed, in its run folder."""


class CellFailed(TpmvsError):
    """A cell raised; its record (status ``failed``) is already on disk."""


@dataclass(frozen=True)
class Cell:
    """What one worker needs to run one cell (plain data: pickled to Ray workers).

    Attributes:
        key: unique name in the grid, e.g. ``"vase/tpmvs-fast-s0"``.
        scene: scene folder (read by the worker: on a cluster, a shared folder).
        run_dir: run folder to write.
        config: the :class:`~tpmvs.recon.config.TrainConfig` as ``to_dict()``.
        labels: columns of the table (scene, method, preset, seed, ...).
        evaluate: evaluate against ``gt/mesh.ply`` (skipped when the scene has none).
        eval_points: surface samples per mesh for the Chamfer distance.
        eval_seed: seed of the evaluation's sampling.
        regions: also the per-region diagnostics of ``evaluate_run`` (``eval/``;
            tens of seconds per cell).
    """

    key: str
    scene: str
    run_dir: str
    config: dict[str, Any]
    labels: dict[str, Any] = field(default_factory=dict)
    evaluate: bool = True
    eval_points: int = 50_000
    eval_seed: int = 0
    regions: bool = True


def _sibling(run_dir: Path, what: str) -> Path:
    return run_dir.parent / f".{run_dir.name}.{what}"


def one_line(e: BaseException) -> str:
    """``Type: message`` on one line (at most 300 characters)."""
    text = " ".join(str(e).split()) or "(no message)"
    name = type(e).__name__
    return f"{name}: {text}"[:300]


def attempts(run_dir: str | Path) -> int:
    """How many times the cell of ``run_dir`` has started since :func:`reset_attempts`."""
    try:
        return int(_sibling(Path(run_dir), "attempts").read_text())
    except (OSError, ValueError):
        return 0


def reset_attempts(run_dir: str | Path) -> None:
    """Forget the attempts of a cell (the driver does this before submitting it)."""
    _sibling(Path(run_dir), "attempts").unlink(missing_ok=True)


def read_record(run_dir: str | Path) -> dict[str, Any] | None:
    """The record of a finished cell, or None when there is none (never run, or
    its process died). A run folder of the older ``run_benchmark`` (``metrics.json``
    with ``train_s``, no record) reads as done."""
    run_dir = Path(run_dir)
    for name in (RECORD, "metrics.json"):
        try:
            d = read_json(run_dir / name)
        except (OSError, ValueError, TpmvsError):
            continue
        if name == RECORD and isinstance(d, dict) and d.get("status") in ("done", "failed"):
            return d
        if name == "metrics.json" and isinstance(d, dict) and "train_s" in d:
            return {"status": "done", "attempts": 1, "train_s": d["train_s"], "metrics": d}
    return None


def _swap_into_place(stage: Path, run_dir: Path) -> None:
    """Replace ``run_dir`` by ``stage`` (two renames; a crash between them leaves no
    run folder, which reads as a cell to run again)."""
    old = _sibling(run_dir, f"old-{os.getpid()}")
    if run_dir.exists():
        shutil.rmtree(old, ignore_errors=True)
        os.replace(run_dir, old)
    os.replace(stage, run_dir)
    shutil.rmtree(old, ignore_errors=True)


def write_failed(cell: Cell, error: str) -> dict[str, Any]:
    """Record a cell that never reported (its worker died every attempt), keeping
    the log of its last attempt when there is one. Returns the record."""
    run_dir = Path(cell.run_dir)
    with folder_lock(run_dir):  # the staging folder is fixed: one writer per cell
        stage = _sibling(run_dir, "partial")
        stage.mkdir(parents=True, exist_ok=True)
        with open(stage / LOG, "a") as f:
            f.write(f"\n[driver] {error}\n")
        record = _record(cell, "failed", error=error, attempt=attempts(run_dir))
        atomic_write_json(stage / RECORD, record)
        _swap_into_place(stage, run_dir)
    return record


def _record(cell: Cell, status: str, **extra: Any) -> dict[str, Any]:
    return {
        "key": cell.key,
        "labels": cell.labels,
        "scene": cell.scene,
        "status": status,
        "error": None,
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        **extra,
    }


def run_cell(cell: Cell, cpu_threads: int | None = None) -> dict[str, Any]:
    """Run one cell in this process and write its run folder.

    Args:
        cell: the cell.
        cpu_threads: torch CPU threads (an executor passes its task's CPU share);
            None: the cell config's ``cpu_threads``.

    Returns:
        The record written to ``run_dir/cell.json`` (status ``done``).

    Raises:
        CellFailed: when the cell raised; its record (``failed``, one-line error)
            and its log, with the traceback, are in the run folder.
    """
    with folder_lock(cell.run_dir):  # two drivers on one cell: the second gets a clear error
        return _run_cell_locked(cell, cpu_threads)


def _run_cell_locked(cell: Cell, cpu_threads: int | None) -> dict[str, Any]:
    run_dir = Path(cell.run_dir)
    stage = _sibling(run_dir, "partial")
    shutil.rmtree(stage, ignore_errors=True)
    stage.mkdir(parents=True)
    attempt = attempts(run_dir) + 1
    atomic_write_text(_sibling(run_dir, "attempts"), str(attempt))
    t0 = time.perf_counter()
    with open(stage / LOG, "w", buffering=1) as log:
        with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
            print(f"[cell] {cell.key}: attempt {attempt} on {socket.gethostname()} "
                  f"pid {os.getpid()}, scene {cell.scene}")  # fmt: skip
            try:
                record = _train_and_evaluate(cell, stage, cpu_threads)
            except Exception as e:  # a failing cell never aborts the grid
                traceback.print_exc(file=log)
                error = one_line(e)
                record = _record(cell, "failed", error=error, attempt=attempt,
                                 wall_s=time.perf_counter() - t0)  # fmt: skip
            else:
                record = _record(cell, "done", attempt=attempt, wall_s=time.perf_counter() - t0,
                                 **record)  # fmt: skip
            print(f"[cell] {record['status']} in {record['wall_s']:.1f} s")
    atomic_write_json(stage / RECORD, record)
    _swap_into_place(stage, run_dir)
    if record["status"] == "failed":
        raise CellFailed(f"{cell.key}: {record['error']}")
    return record


def _train_and_evaluate(cell: Cell, stage: Path, cpu_threads: int | None) -> dict[str, Any]:
    from tpmvs.data import load_scene
    from tpmvs.evaluate.report import write_json
    from tpmvs.evaluate.run import evaluate_run
    from tpmvs.recon.config import TrainConfig
    from tpmvs.recon.trainer import reconstruct

    cfg = TrainConfig.from_dict(cell.config).replace(progress=False)
    if cpu_threads is not None:
        cfg = cfg.replace(cpu_threads=int(cpu_threads))
    scene = load_scene(cell.scene)
    t = time.perf_counter()
    result = reconstruct(
        scene, stage, cfg, callback=lambda step, s, _f: print(f"[train] step {step} at {s:.1f} s")
    )
    train_s = time.perf_counter() - t
    resolved = read_json(stage / "config.json")
    out: dict[str, Any] = {
        "steps": result.steps,
        "train_s": train_s,
        "cpu_threads": resolved.get("resolved_cpu_threads"),
        "device": resolved.get("resolved_device"),
        "metrics": None,
    }
    if cell.evaluate and scene.gt is not None and scene.gt.mesh_path is not None:
        m = evaluate_run(stage, scene, n_points=cell.eval_points, seed=cell.eval_seed,
                         error_maps=False, progress=False, regions=cell.regions)  # fmt: skip
        m["mesh"] = str(Path(cell.run_dir) / "mesh.ply")  # where it is once swapped into place
        write_json(stage / "metrics.json", {**m, "train_s": train_s})
        out["metrics"] = {k: v for k, v in m.items() if not isinstance(v, (list, dict))}
        out["metrics"]["icp_rotation_deg"] = m.get("alignment", {}).get("rotation_deg")
    return out
