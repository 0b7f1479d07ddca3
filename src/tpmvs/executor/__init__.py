"""Executors for grids of reconstructions: ``local`` (in-process) or ``ray`` (a cluster).

A grid is a list of :class:`Cell` (scene, method, preset, seed → one run folder).
:func:`run_grid` runs them, each cell writing its run folder and record
atomically; the table is read back from disk (``table_row``), so ``resume``
skips finished cells. Used by ``tpmvs batch`` and ``tpmvs benchmark``. Ray is an
optional extra (``pip install 'tpmvs[ray]'``), imported only when used.
"""

from tpmvs.executor.cell import Cell, CellFailed, read_record, run_cell
from tpmvs.executor.grid import EXECUTORS, run_grid
from tpmvs.executor.table import markdown_table, table_row, write_csv

__all__ = [
    "EXECUTORS",
    "Cell",
    "CellFailed",
    "markdown_table",
    "read_record",
    "run_cell",
    "run_grid",
    "table_row",
    "write_csv",
]
