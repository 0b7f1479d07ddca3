"""``run_grid``: run many cells on an executor and read back what they wrote.

The driver decides which cells to run (``resume`` skips cells whose run folder
records ``done``), hands them to the executor — ``local`` (this process, one
after another) or ``ray`` (one Ray task per cell) — shows a progress bar over
cells, and at the end reads every cell's record from disk: the table is built
from the run folders, not from what the workers returned, so an interrupted or
re-run grid gives the same table.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

from tqdm import tqdm

from tpmvs.errors import InputError
from tpmvs.executor.cell import Cell, read_record, reset_attempts

EXECUTORS = ("local", "ray")
"""Known executors."""


class Progress:
    """A tqdm bar over cells with done / running / failed counts."""

    def __init__(self, total: int, skipped: int, enabled: bool) -> None:
        self.done, self.failed, self.running = skipped, 0, 0
        self.bar = tqdm(total=total, initial=skipped, desc="cells", unit="cell",
                        disable=not enabled, dynamic_ncols=True, file=sys.stderr)  # fmt: skip
        self._show()

    def _show(self) -> None:
        self.bar.set_postfix_str(f"done {self.done}, running {self.running}, failed {self.failed}")

    def set_running(self, n: int) -> None:
        if n != self.running:
            self.running = n
            self._show()

    def finish(self, ok: bool) -> None:
        """One cell ended (done or, after its retries, failed)."""
        if ok:
            self.done += 1
        else:
            self.failed += 1
        self.bar.update(1)
        self._show()

    def close(self) -> None:
        self.bar.close()


def missing_record(cell: Cell) -> dict[str, Any]:
    """The table's record of a cell that left nothing on disk."""
    return {"key": cell.key, "labels": cell.labels, "status": "missing", "attempt": 0,
            "error": "no record in the run folder (never finished)"}  # fmt: skip


def run_grid(
    cells: Sequence[Cell],
    executor: str = "local",
    resume: bool = False,
    retries: int = 1,
    cpus_per_cell: float = 1,
    gpus_per_cell: float = 0,
    address: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    log: Any = None,
) -> list[dict[str, Any]]:
    """Run ``cells`` and return their records, read from their run folders.

    Args:
        cells: the grid (unique keys and run folders).
        executor: ``local`` or ``ray``.
        resume: skip cells whose run folder already records ``done``.
        retries: extra attempts of a failing cell (a raised error or, on Ray, a
            dead worker) before it is recorded as failed.
        cpus_per_cell: CPUs each Ray task declares; its torch threads follow.
        gpus_per_cell: GPUs each Ray task declares (1 with ``--device cuda``).
        address: Ray cluster to join (``auto`` or ``HOST:PORT``); None starts a
            local one for the grid and shuts it down after.
        workers: size of a locally started Ray cluster in cells at once
            (default: as many as the machine's CPUs allow).
        progress: show the bar over cells.
        log: called with one line per event worth telling (skipped cells).

    Returns:
        One record per cell, in order: ``status`` (``done``, ``failed`` or
        ``missing``), ``error`` (one line), ``attempt``, ``train_s``, ``metrics``...
    """
    if executor not in EXECUTORS:
        raise InputError("executor", f"unknown executor {executor!r}; use one of {EXECUTORS}")
    if retries < 0:
        raise InputError("retries", f"must be 0 or more, got {retries}")
    if cpus_per_cell <= 0:
        raise InputError("cpus_per_cell", f"must be positive, got {cpus_per_cell}")
    keys = [c.key for c in cells]
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise InputError("cells", f"duplicate cell keys {dup}")
    if len({c.run_dir for c in cells}) != len(cells):
        raise InputError("cells", "two cells write the same run folder")
    todo = [c for c in cells if not (resume and _is_done(c))]
    if log is not None and len(todo) < len(cells):
        log(f"resume: {len(cells) - len(todo)} of {len(cells)} cells already done, skipped")
    for c in todo:
        reset_attempts(c.run_dir)
    bar = Progress(len(cells), len(cells) - len(todo), progress)
    try:
        if executor == "local":
            from tpmvs.executor.local import run_local

            run_local(todo, retries, bar)
        else:
            from tpmvs.executor.ray_cluster import run_ray

            run_ray(todo, retries, cpus_per_cell, gpus_per_cell, address, workers, bar)
    finally:
        bar.close()
    return [read_record(c.run_dir) or missing_record(c) for c in cells]


def _is_done(cell: Cell) -> bool:
    record = read_record(cell.run_dir)
    return record is not None and record.get("status") == "done"
