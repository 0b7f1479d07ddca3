"""The summary table of a grid: one row per cell, from the records on disk.

``results.csv`` holds every column; ``table.md`` the ones a reader compares
(metrics of done cells, the one-line error of failed ones).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

from tpmvs._atomic import atomic_write_text

METRICS = ("chamfer", "chamfer_rel", "accuracy", "completeness", "precision", "recall",
           "fscore", "threshold", "normal_mae_deg", "normal_median_deg", "coverage",
           "icp_rotation_deg")  # fmt: skip
"""Metric columns, from the cell's ``metrics`` (empty for scenes without ground truth)."""


def table_row(record: dict[str, Any]) -> dict[str, Any]:
    """One flat row of ``record`` (labels first, then status, metrics, times, error)."""
    m = record.get("metrics") or {}
    train_s = record.get("train_s")
    return {
        **record.get("labels", {}),
        "status": record.get("status"),
        "attempts": record.get("attempt"),
        "steps": record.get("steps"),
        **{k: m.get(k) for k in METRICS},
        "train_s": None if train_s is None else round(float(train_s), 1),
        "wall_s": None if record.get("wall_s") is None else round(float(record["wall_s"]), 1),
        "cpu_threads": record.get("cpu_threads"),
        "host": record.get("host"),
        "error": record.get("error"),
    }


def _fmt(x: Any, spec: str, scale: float = 1.0) -> str:
    if x is None or x == "":
        return "–"
    try:
        return format(float(x) * scale, spec)
    except (TypeError, ValueError):
        return str(x)


def markdown_table(rows: list[dict[str, Any]], labels: tuple[str, ...]) -> str:
    """A Markdown table of ``rows`` (see :func:`table_row`) with the ``labels`` columns."""
    head = [*labels, "status", "Chamfer (mm)", "Chamfer (% diag)", "normal MAE (°)",
            "F-score", "steps", "train (s)", "tries", "error"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [str(r.get(k, "")) for k in labels]
        cells += [
            str(r["status"]),
            _fmt(r["chamfer"], ".3f", 1e3),
            _fmt(r["chamfer_rel"], ".2f", 100),
            _fmt(r["normal_mae_deg"], ".2f"),
            _fmt(r["fscore"], ".3f"),
            _fmt(r["steps"], ".0f"),
            _fmt(r["train_s"], ".0f"),
            _fmt(r["attempts"], ".0f"),
            (r.get("error") or "").replace("|", "/"),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_csv(path: Path, rows: list[dict[str, Any]]) -> Path:
    """``rows`` as CSV (the columns of the first row; None as an empty field)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]) if rows else [], extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    return atomic_write_text(path, buf.getvalue())
