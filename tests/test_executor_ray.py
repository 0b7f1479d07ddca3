"""The ``ray`` executor on a local Ray cluster of 2 CPUs (one start for the module).

A tiny grid (2 scenes × 2 methods, 3 steps each) runs once with ``local`` and once
with ``ray``; the Ray run also holds a bad scene and loses the worker of one cell
half-way through its first attempt (killed with SIGKILL from outside, as an
out-of-memory killer would). The tables must agree and the faults must leave
exactly one record per cell.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import pytest

ray = pytest.importorskip("ray", reason="the Ray executor needs ray (pip install 'tpmvs[ray]')")
pytestmark = pytest.mark.slow  # one Ray start and ~10 tiny cells: ~40 s on 2 idle cores

from tpmvs.executor import Cell, run_grid, table_row  # noqa: E402
from tpmvs.executor.cell import attempts  # noqa: E402
from tpmvs.recon.config import preset  # noqa: E402

METHODS = ("tpmvs", "idr")
METRICS = ("chamfer", "chamfer_rel", "normal_mae_deg", "normal_median_deg", "fscore",
           "coverage")  # fmt: skip
KILLED = "vase/idr"
"""The cell whose worker is killed during its first attempt."""
EPOCHS = {KILLED: 20}
"""The killed cell trains 60 steps, not 3: the killer must find it running on a busy box."""


@pytest.fixture(scope="module")
def cluster():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             object_store_memory=100 * 2**20)  # fmt: skip
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    from tpmvs.simulate import Sensor, SimConfig, load_object, simulate_scene

    root = tmp_path_factory.mktemp("scenes")
    cfg = SimConfig(n_views=6, sensor=Sensor(64, 48, 60.0), seed=0)
    for name in ("sphere", "vase"):
        simulate_scene(load_object(name), root / name, cfg, progress=False)
    (root / "bad").mkdir()
    (root / "bad" / "scene.json").write_text('{"format": "tpmvs-scene/1"')  # cut short
    return root


def cells(scenes, out, with_bad=False):
    cfg = preset("small").replace(epochs=1, steps_per_epoch=3, batch_pixels=128,
                                  eikonal_points=64, mesh_resolution=32, normal_maps=False,
                                  cpu_threads=1)  # fmt: skip
    names = ("sphere", "vase", "bad") if with_bad else ("sphere", "vase")
    return [Cell(f"{s}/{m}", str(scenes / s), str(out / s / m),
                 cfg.replace(method=m, epochs=EPOCHS.get(f"{s}/{m}", 1)).to_dict(),
                 {"scene": s, "method": m}, eval_points=2000, regions=False)
            for s in names for m in METHODS]  # fmt: skip


@pytest.fixture(scope="module")
def local_records(scenes, tmp_path_factory):
    return run_grid(cells(scenes, tmp_path_factory.mktemp("local")), "local", progress=False)


def kill_first_attempt(run_dir, killed, grid_done):
    """Wait for the cell's first attempt to start training, then SIGKILL its worker.

    Polls until the grid is over, not for a fixed time: on a loaded box the Ray
    workers (niced) may need minutes to reach the cell (a 120 s deadline once
    missed it while two benchmark jobs held both cores)."""
    log = run_dir.parent / f".{run_dir.name}.partial" / "cell.log"
    while not grid_done.is_set():
        text = log.read_text() if log.is_file() else ""
        if "attempt 1" in text and "[train]" in text:
            pid = int(text.split(" pid ", 1)[1].split(",", 1)[0])
            assert pid != os.getpid()  # a Ray worker, not this process
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)
            return
        time.sleep(0.02)


@pytest.fixture(scope="module")
def ray_run(cluster, scenes, tmp_path_factory):
    out = tmp_path_factory.mktemp("ray")
    grid = cells(scenes, out, with_bad=True)
    killed: list[int] = []
    done = threading.Event()
    killer = threading.Thread(
        target=kill_first_attempt, args=(out / "vase" / "idr", killed, done), daemon=True
    )
    killer.start()
    try:
        records = run_grid(grid, "ray", retries=1, cpus_per_cell=1, progress=False)
    finally:
        done.set()
        killer.join()
    return grid, records, killed


def test_ray_table_equals_local(local_records, ray_run):
    _, ray_records, _ = ray_run
    by_key = {r["key"]: r for r in ray_records}
    assert len(local_records) == 4
    for loc in local_records:
        rr = by_key[loc["key"]]
        assert loc["status"] == rr["status"] == "done"
        assert rr["pid"] != os.getpid() and loc["pid"] == os.getpid()
        a, b = table_row(loc), table_row(rr)
        for k in METRICS:
            assert b[k] == pytest.approx(a[k], rel=1e-6, abs=1e-9), (loc["key"], k)
        want = 3 * EPOCHS.get(loc["key"], 1)
        assert a["steps"] == b["steps"] == want and b["cpu_threads"] == 1


def test_ray_grid_survives_a_killed_worker_and_a_bad_scene(ray_run):
    grid, records, killed = ray_run
    assert len(killed) == 1, "the killer never found the cell running"
    assert [r["key"] for r in records] == [c.key for c in grid]  # one record per cell
    status = {r["key"]: r["status"] for r in records}
    assert status == {c.key: "failed" if c.key.startswith("bad/") else "done" for c in grid}
    by_key = {r["key"]: r for r in records}
    assert by_key[KILLED]["attempt"] == 2 and by_key[KILLED]["pid"] != killed[0]
    for c in grid:  # nobody else ran twice; the bad scene used its retry
        want = 2 if c.key == KILLED or c.key.startswith("bad/") else 1
        assert attempts(c.run_dir) == by_key[c.key]["attempt"] == want, c.key
    for key in ("bad/tpmvs", "bad/idr"):
        err = by_key[key]["error"]
        assert "scene.json" in err and "\n" not in err
    assert not any(p.name.endswith(".partial") for c in grid
                   for p in os.scandir(os.path.dirname(c.run_dir)))  # fmt: skip


def test_batch_command_on_ray_gives_the_same_row(cluster, scenes, local_records, tmp_path):
    import csv

    from tpmvs.cli.main import main

    out = tmp_path / "out"
    rc = main(["batch", str(scenes / "sphere"), str(out), "--executor", "ray",
               "--presets", "small", "--set", "epochs=1", "--set", "steps_per_epoch=3",
               "--set", "batch_pixels=128", "--set", "eikonal_points=64",
               "--set", "mesh_resolution=32", "--eval-points", "2000", "--no-regions",
               "--no-progress"])  # fmt: skip
    assert rc == 0
    assert "| sphere | tpmvs | small | 0 | done |" in (out / "table.md").read_text()
    with open(out / "results.csv") as f:
        (row,) = list(csv.DictReader(f))
    want = table_row(next(r for r in local_records if r["key"] == "sphere/tpmvs"))
    for k in METRICS:
        assert float(row[k]) == pytest.approx(want[k], rel=1e-6), k
    assert row["cpu_threads"] == "1" and row["attempts"] == "1"


def test_benchmark_on_ray_simulates_and_reconstructs_like_local(cluster, tmp_path):
    pytest.importorskip("mitsuba", reason="the benchmark's scenes have a visible modality")
    from tpmvs.evaluate.benchmark import run_benchmark

    kw = {"preset": "tiny", "figure": False, "log": lambda s: None,
          "overrides": {"cpu_threads": 1}}  # fmt: skip
    loc = run_benchmark(["sphere"], ["mvas"], tmp_path / "local", **kw)
    on_ray = run_benchmark(["sphere"], ["mvas"], tmp_path / "ray", executor="ray", **kw)
    assert ray.is_initialized()  # the module's cluster was used, not shut down
    (a,), (b,) = loc, on_ray
    assert a["status"] == b["status"] == "done"
    for k in METRICS:
        assert b[k] == pytest.approx(a[k], rel=1e-6), k
    rec = json.loads((tmp_path / "ray/runs/sphere/mvas/cell.json").read_text())
    assert rec["pid"] != os.getpid()
