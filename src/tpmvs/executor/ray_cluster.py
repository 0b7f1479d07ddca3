"""The ``ray`` executor: one Ray task per cell (needs ``pip install 'tpmvs[ray]'``).

Each task declares ``num_cpus`` (and ``num_gpus`` for CUDA cells), sets its torch
threads to its CPU share and runs :func:`tpmvs.executor.cell.run_cell` on the
worker; the worker reads the scene and writes the run folder itself, so on a
multi-node cluster both live on a folder every node sees (``docs/scale.md``).
Ray re-runs a task whose worker died, and (``retry_exceptions``) one that raised,
up to ``retries`` times.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from tpmvs.errors import TpmvsError
from tpmvs.executor.cell import Cell, CellFailed, one_line, read_record, run_cell, write_failed

WAIT_S = 0.5
"""Seconds between progress-bar updates while tasks run."""


def import_ray():
    """The ``ray`` module, or a one-line error saying how to install it."""
    try:
        import ray
    except ImportError as e:
        raise TpmvsError(
            "--executor ray needs the ray package: pip install 'tpmvs[ray]' (or pip install ray)"
        ) from e
    return ray


def _task(cell: Cell, cpus: float) -> dict[str, Any]:
    """The body of one Ray task (module level, so that workers import it by name)."""
    return run_cell(cell, cpu_threads=max(1, int(cpus)))


def local_cpus(address: str | None, workers: int | None, cpus_per_cell: float) -> int | None:
    """CPUs of a locally started cluster: ``workers`` cells' worth, else all CPUs;
    None when joining a cluster (its nodes say what they have)."""
    import math
    import os

    if address:
        return None
    if workers is not None:
        return math.ceil(workers * cpus_per_cell)
    return os.cpu_count()


def map_on_ray(fn: Any, calls: Sequence[tuple], num_cpus: float = 1, retries: int = 1) -> list:
    """``[fn(*args) for args in calls]`` as Ray tasks on the initialised cluster
    (``fn`` defined at module level, so that workers import it by name)."""
    ray = import_ray()
    remote = ray.remote(fn).options(num_cpus=num_cpus, max_retries=retries,
                                    retry_exceptions=True)  # fmt: skip
    return ray.get([remote.remote(*args) for args in calls])


def init_ray(address: str | None, num_cpus: int | None = None, **kw: Any) -> bool:
    """Connect to ``address`` or start a local cluster of ``num_cpus`` CPUs.

    Returns:
        True when this call started or connected Ray (the caller shuts it down),
        False when Ray was already initialised in this process.
    """
    ray = import_ray()
    if ray.is_initialized():
        return False
    opts: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, **kw}
    if address:
        try:
            ray.init(address=address, **opts)
        except (ConnectionError, ValueError) as e:
            raise TpmvsError(
                f"--address {address}: cannot join a Ray cluster there ({one_line(e)}); "
                "start one with `ray start --head`, or leave --address out"
            ) from e
    else:
        ray.init(num_cpus=num_cpus, **opts)
    return True


def run_ray(
    cells: Sequence[Cell],
    retries: int,
    cpus_per_cell: float,
    gpus_per_cell: float,
    address: str | None,
    workers: int | None,
    bar: Any,
) -> None:
    """Submit every cell as a task, wait for all, record the ones that died.

    A cell whose task failed after its retries has a ``failed`` record: its own
    (it raised) or one written here (its worker died every time). On Ctrl-C the
    pending tasks are cancelled; finished cells stay on disk.
    """
    ray = import_ray()
    started = init_ray(address, local_cpus(address, workers, cpus_per_cell))
    try:
        remote = ray.remote(_task).options(
            num_cpus=cpus_per_cell,
            num_gpus=gpus_per_cell,
            max_retries=retries,
            retry_exceptions=True,
        )
        pending = {remote.remote(cell, cpus_per_cell): cell for cell in cells}
        capacity = max(1, int(ray.cluster_resources().get("CPU", 1) // cpus_per_cell))
        try:
            while pending:
                bar.set_running(min(len(pending), capacity))
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=WAIT_S)
                for ref in ready:
                    cell = pending.pop(ref)
                    bar.finish(_collect(ray, ref, cell))
        except KeyboardInterrupt:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
        bar.set_running(0)
    finally:
        if started:
            ray.shutdown()


def _collect(ray: Any, ref: Any, cell: Cell) -> bool:
    """True if the cell is done; otherwise make sure a failed record is on disk."""
    try:
        ray.get(ref)
        return True
    except ray.exceptions.RayTaskError as e:
        cause = getattr(e, "cause", None)
        if isinstance(e, CellFailed) or isinstance(cause, CellFailed):
            record = read_record(cell.run_dir)
            if record is not None and record.get("status") == "failed":
                return False
        write_failed(cell, one_line(cause if cause is not None else e))
    except ray.exceptions.RayError as e:  # the worker died on every attempt
        write_failed(cell, f"worker died ({type(e).__name__})")
    return False
