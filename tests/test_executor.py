"""The grid driver with the ``local`` executor: records on disk, retries, failures,
``--resume`` after Ctrl-C of the driver, and the errors of bad arguments (the Ray
executor has its own module, ``test_executor_ray.py``)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from tpmvs.cli.batch import find_scenes
from tpmvs.cli.main import main
from tpmvs.errors import InputError, SceneError, TpmvsError
from tpmvs.executor import Cell, read_record, run_grid
from tpmvs.recon.config import preset

TINY = ["--presets", "small", "--set", "epochs=1", "--set", "steps_per_epoch=3", "--no-regions",
        "--set", "batch_pixels=128", "--set", "eikonal_points=64", "--set", "mesh_resolution=32",
        "--eval-points", "2000", "--threads", "1", "--no-progress"]  # fmt: skip
"""A few steps of the small preset: seconds per cell."""


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    from tpmvs.simulate import Sensor, SimConfig, load_object, simulate_scene

    root = tmp_path_factory.mktemp("scenes")
    cfg = SimConfig(n_views=6, sensor=Sensor(64, 48, 60.0), seed=0)
    simulate_scene(load_object("sphere"), root / "sphere", cfg, progress=False)
    bad = root / "bad"
    bad.mkdir()
    (bad / "scene.json").write_text("{ not json")
    return root


def test_scene_discovery_and_bad_arguments(scenes, tmp_path):
    assert find_scenes([scenes / "sphere"]) == [scenes / "sphere"]
    assert find_scenes([scenes]) == [scenes / "bad", scenes / "sphere"]
    with pytest.raises(SceneError, match="neither a scene folder"):
        find_scenes([tmp_path])
    with pytest.raises(InputError, match="two scenes named"):
        find_scenes([scenes, scenes / "sphere"])
    cell = Cell("a", str(scenes / "sphere"), str(tmp_path / "a"), {})
    with pytest.raises(InputError, match="duplicate cell keys"):
        run_grid([cell, cell])
    with pytest.raises(InputError, match="executor"):
        run_grid([cell], executor="dask")
    assert main(["batch", str(scenes / "sphere"), str(tmp_path / "o"), "--methods", "nerf"]) == 1


def test_ray_missing_fails_at_use_not_at_import(monkeypatch, tmp_path, scenes):
    import tpmvs.executor.ray_cluster as rc  # importable without ray

    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    with pytest.raises(TpmvsError, match=r"pip install 'tpmvs\[ray\]'"):
        rc.import_ray()
    cell = Cell("a", str(scenes / "sphere"), str(tmp_path / "a"), {})
    with pytest.raises(TpmvsError, match=r"tpmvs\[ray\]"):
        run_grid([cell], executor="ray", progress=False)


def test_failing_cell_is_retried_then_recorded(scenes, tmp_path):
    cfg = preset("small").to_dict()
    cell = Cell("bad/tpmvs", str(scenes / "bad"), str(tmp_path / "runs" / "bad"), cfg,
                {"scene": "bad"})  # fmt: skip
    (record,) = run_grid([cell], retries=2, progress=False)
    assert record["status"] == "failed" and record["attempt"] == 3
    assert "scene.json" in record["error"] and "\n" not in record["error"]
    assert record == read_record(tmp_path / "runs" / "bad")
    log = (tmp_path / "runs" / "bad" / "cell.log").read_text()
    assert log.count("[cell] bad/tpmvs: attempt") == 1  # the folder holds the last attempt
    assert "Traceback" in log and "attempt 3" in log
    assert not any(p.name.endswith(".partial") for p in (tmp_path / "runs").iterdir())


@pytest.mark.slow
def test_resume_after_ctrl_c_recomputes_no_finished_cell(scenes, tmp_path, capsys):
    out = tmp_path / "out"
    # 40 steps a cell, not 3: the second cell must outlast the poll below
    args = ["batch", str(scenes / "sphere"), str(out), "--seeds", "0,1", *TINY,
            "--set", "steps_per_epoch=40"]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1"}

    def ctrl_c_as_in_a_terminal():
        # a shell without job control starts `cmd &` with SIGINT ignored, and Python
        # then installs no KeyboardInterrupt handler: the driver ran both cells and
        # returned 0 (both cells' wall times in the record). Ctrl-C in a terminal is
        # the default disposition.
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    driver = subprocess.Popen([sys.executable, "-m", "tpmvs", *args], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              preexec_fn=ctrl_c_as_in_a_terminal)  # fmt: skip
    runs = out / "runs" / "sphere"
    deadline = time.monotonic() + 120
    while not list(runs.glob("*/cell.json")) and time.monotonic() < deadline:
        time.sleep(0.05)
    driver.send_signal(signal.SIGINT)
    _, err = driver.communicate(timeout=60)
    walls = [json.loads(p.read_text()).get("wall_s") for p in runs.glob("*/cell.json")]
    assert driver.returncode == 130, (f"cells' wall s {walls}", err.decode()[-2000:])
    finished = {p.parent.name: (p.stat().st_mtime_ns, p.read_bytes())
                for p in runs.glob("*/cell.json")}  # fmt: skip
    assert len(finished) == 1, "the driver was interrupted too late to test anything"
    for name in finished:
        assert json.loads((runs / name / "cell.json").read_text())["status"] == "done"

    assert main([*args, "--resume"]) == 0
    said = capsys.readouterr().out
    assert "resume: 1 of 2 cells already done, skipped" in said
    for name, (mtime, data) in finished.items():  # untouched: not recomputed
        p = runs / name / "cell.json"
        assert (p.stat().st_mtime_ns, p.read_bytes()) == (mtime, data)
    records = [read_record(runs / f"tpmvs-small-s{s}") for s in range(2)]
    assert [r["status"] for r in records] == ["done"] * 2
    assert len({r["pid"] for r in records}) == 2  # the finished ones by the first driver
    table = (out / "table.md").read_text()
    assert table.count("| sphere | tpmvs | small |") == 2 and "failed" not in table


def test_scene_without_ground_truth_is_reconstructed_not_evaluated(scenes, tmp_path):
    import shutil

    shutil.copytree(scenes / "sphere", tmp_path / "capture")
    shutil.rmtree(tmp_path / "capture" / "gt")  # a real capture has no ground truth
    out = tmp_path / "out"
    assert main(["batch", str(tmp_path / "capture"), str(out), *TINY]) == 0
    run = out / "runs" / "capture" / "tpmvs-small-s0"
    record = read_record(run)
    assert record["status"] == "done" and record["metrics"] is None and record["steps"] == 3
    assert (run / "mesh.ply").is_file() and not (run / "metrics.json").exists()
    assert "| capture | tpmvs | small | 0 | done | – |" in (out / "table.md").read_text()
