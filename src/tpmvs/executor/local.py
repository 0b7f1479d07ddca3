"""The ``local`` executor: every cell in this process, one after another."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from tpmvs.executor.cell import Cell, CellFailed, run_cell


def run_local(cells: Sequence[Cell], retries: int, bar: Any) -> None:
    """Run ``cells`` in order, each up to ``1 + retries`` times until it succeeds.

    A cell that keeps failing is left recorded as failed; Ctrl-C propagates (the
    cells already finished stay on disk). Torch's thread count is restored after
    each cell (the trainer sets it from the cell's config).
    """
    import torch

    threads = torch.get_num_threads()
    for cell in cells:
        bar.set_running(1)
        ok = False
        try:
            for _ in range(1 + retries):
                try:
                    run_cell(cell)
                except CellFailed:
                    continue
                ok = True
                break
        finally:
            torch.set_num_threads(threads)
            bar.set_running(0)
        bar.finish(ok)
