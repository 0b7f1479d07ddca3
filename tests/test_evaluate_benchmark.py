"""``tpmvs benchmark``: the whole path (simulate, three methods, evaluate, table,
figure) on a tiny scene for a few steps, and the table's bookkeeping."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from tpmvs.cli.main import main
from tpmvs.errors import InputError
from tpmvs.evaluate.benchmark import METHOD_MODALITY, parse_object, run_benchmark
from tpmvs.evaluate.figure import results_table

pytest.importorskip("mitsuba", reason="the visible modality (MVAS input) needs mitsuba")


def row(obj, method, cd, ne):
    return {"object": obj, "material": "glass", "method": method, "modality": "thermal",
            "chamfer": cd, "chamfer_rel": cd / 0.15, "normal_mae_deg": ne,
            "normal_median_deg": ne, "fscore": 0.5, "coverage": 1.0, "train_s": 3.0}  # fmt: skip


def test_results_table_bolds_the_best_of_each_object():
    rows = [row("a", "tpmvs", 1e-3, 9.0), row("a", "mvas", 2e-3, 5.0), row("b", "idr", 3e-3, 7.0)]
    rows.append(row("b", "tpmvs", math.nan, math.nan))
    lines = results_table(rows).splitlines()
    assert len(lines) == 2 + len(rows)
    assert "**1.000**" in lines[2] and "**9.00**" not in lines[2]
    assert "**5.00**" in lines[3] and "**2.000**" not in lines[3]
    assert "**3.000**" in lines[4] and "**7.00**" in lines[4]
    assert "–" in lines[5]


def test_parse_object_and_bad_input():
    o = parse_object("vase:glass")
    assert (o.name, o.source, o.material) == ("vase", "vase", "glass")
    with pytest.raises(InputError, match="objects"):
        parse_object("teapot")
    with pytest.raises(InputError, match="not found"):
        parse_object("/nonexistent/mesh.obj")
    with pytest.raises(InputError, match="methods"):
        run_benchmark(["sphere"], ["nerf"], "/tmp/never-written")


@pytest.mark.slow
def test_benchmark_whole_path_tiny(tmp_path):
    out = tmp_path / "bench"
    rc = main(["benchmark", "--objects", "sphere", "--methods", "tpmvs,mvas,idr",
               "--preset", "tiny", "--out", str(out), "--threads", "1"])  # fmt: skip
    assert rc == 0
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["method"] for r in rows] == ["tpmvs", "mvas", "idr"]
    for r in rows:
        assert r["modality"] == METHOD_MODALITY[r["method"]]
        m = json.loads((out / "runs" / "sphere" / r["method"] / "metrics.json").read_text())
        assert float(r["chamfer"]) == pytest.approx(m["chamfer"])
        assert np.isfinite(m["chamfer"]) and 0 <= m["normal_mae_deg"] <= 180
    # the same budget for every method: identical configs but for method/modality
    cfgs = [json.loads((out / "runs" / "sphere" / m / "config.json").read_text())
            for m in ("tpmvs", "mvas", "idr")]  # fmt: skip
    for c in cfgs:
        run_specific = ("method", "modality", "resolved_device", "total_steps", "steps_per_epoch")
        for k in (*run_specific, "phase_report"):  # what the data say, not the budget
            c.pop(k, None)
    assert cfgs[0] == cfgs[1] == cfgs[2]
    table = (out / "table.md").read_text()
    assert table.count("| sphere |") == 3
    png = (out / "figure.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) < 1_000_000
