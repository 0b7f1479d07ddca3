"""Hardening: unsafe checkpoints, folder locks, determinism, disk faults, oversized input.

The fault table these tests back is docs/hardening.md.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from tpmvs._lock import folder_lock, lock_path
from tpmvs._safe_json import MAX_DEPTH, nesting_depth, read_json
from tpmvs.cli.main import main
from tpmvs.data import load_scene, write_scene
from tpmvs.errors import SceneError
from tpmvs.fields import FieldConfig
from tpmvs.recon import preset, reconstruct
from tpmvs.recon.checkpoint import check_plain, load_checkpoint, save_checkpoint
from tpmvs.recon.synthetic import sphere_scene
from tpmvs.render import TraceConfig, VisibilityConfig


def tiny(**kw):
    """Seconds-long training: a 32-wide MLP, 10 steps on a 48x36 sphere scene."""
    cfg = preset("small").replace(
        field=FieldConfig(width=32, n_freqs=2),
        epochs=2,
        steps_per_epoch=5,
        batch_pixels=192,
        eikonal_points=64,
        trace=TraceConfig(n_steps=16, n_samples=24, n_secant=4),
        vis=VisibilityConfig(n_steps=8),
        mesh_resolution=32,
        progress=False,
        log_every=5,
        cpu_threads=1,
        device="cpu",
        normal_maps=False,
    )
    return cfg.replace(**kw)


@pytest.fixture(scope="module")
def scene():
    return sphere_scene(n_views=4, width=48, height=36)


@pytest.fixture(scope="module")
def scene_dir(scene, tmp_path_factory):
    root = tmp_path_factory.mktemp("hardening") / "scene"
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    mesh.apply_translation([0.01, -0.02, 0.03])
    write_scene(root, scene, gt_mesh=mesh)
    return root


@pytest.fixture(scope="module")
def tiny_json(tmp_path_factory):
    p = tmp_path_factory.mktemp("cfg") / "tiny.json"
    p.write_text(json.dumps({k: v for k, v in tiny().to_dict().items() if k != "progress"}))
    return p


def _one_error_line(err: str, command: str, *needles: str) -> str:
    """The one line the user reads: no traceback; progress bars (tqdm) aside."""
    assert "Traceback" not in err, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip() and "it/s]" not in ln]
    assert len(lines) == 1, err
    assert lines[0].startswith(f"tpmvs {command}: error: "), err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


# ---------------------------------------------------------------- checkpoints


class _CreatesFile:
    """Unpickling this object opens (creates) ``path``: code run by the loader."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_crafted_checkpoint_is_refused_by_resume_and_runs_no_code(
    scene_dir, tiny_json, tmp_path, capsys
):
    out = tmp_path / "run"
    marker = tmp_path / "pwned"
    state = {"step": 3, "modules": {}, "config": {"x": _CreatesFile(marker)}}
    ckpt = out / "checkpoints" / "latest.pt"
    ckpt.parent.mkdir(parents=True)
    torch.save(state, ckpt)
    # the oracle: an unrestricted torch.load of this file does run the code
    control = tmp_path / "control.pt"
    torch.save({"x": _CreatesFile(tmp_path / "control-ran")}, control)
    torch.load(control, weights_only=False)
    assert (tmp_path / "control-ran").exists()

    args = ["reconstruct", str(scene_dir), str(out), "--config", str(tiny_json), "--resume"]
    assert main([*args, "--no-progress"]) == 1
    line = _one_error_line(capsys.readouterr().err, "reconstruct", str(ckpt), "refused")
    assert "it asks for io.open" in line  # names what the file asked for
    assert not marker.exists()
    assert not (out / "mesh.ply").exists()


def test_checkpoints_hold_plain_types_and_resume_through_weights_only(scene, tmp_path):
    res = reconstruct(scene, tmp_path, tiny())
    st = torch.load(res.checkpoint_path, weights_only=True)  # raises if anything else
    check_plain(st)
    assert st["step"] == 10 and isinstance(st["config"], dict)
    with pytest.raises(TypeError, match=r"state\['rng'\] is a numpy.ndarray"):
        save_checkpoint(tmp_path / "bad.pt", {"rng": np.zeros(3)})
    assert not (tmp_path / "bad.pt").exists()
    (tmp_path / "list.pt").write_bytes((tmp_path / "checkpoints" / "latest.pt").read_bytes()[:50])
    with pytest.raises(SceneError, match="unreadable checkpoint"):
        load_checkpoint(tmp_path / "list.pt", torch.device("cpu"))


# ---------------------------------------------------------------- locks

_HOLD = textwrap.dedent(
    """
    import sys, time
    from tpmvs._lock import folder_lock
    with folder_lock(sys.argv[1]):
        print("held", flush=True)
        time.sleep(60)
    """
)


def _holder(folder: Path) -> subprocess.Popen:
    p = subprocess.Popen(
        [sys.executable, "-c", _HOLD, str(folder)], stdout=subprocess.PIPE, text=True
    )
    assert p.stdout.readline().strip() == "held"
    return p


def test_second_writer_of_a_folder_gets_one_error_line_and_a_killed_one_blocks_nothing(
    tmp_path, capsys
):
    out = tmp_path / "scene"
    sim = ["simulate", "sphere", str(out), "--views", "3", "--resolution", "32", "24", "--quiet"]
    holder = _holder(out)
    try:
        assert main(sim) == 1
        line = _one_error_line(capsys.readouterr().err, "simulate", str(out), "in use")
        assert f"pid {holder.pid}" in line
        assert not out.exists()
        assert main([*sim[:2], str(tmp_path / "other"), *sim[3:]]) == 0  # per folder
    finally:
        holder.send_signal(signal.SIGKILL)  # a crash: no clean-up code runs
        holder.wait()
    assert lock_path(out).exists()  # the crashed holder's file is still there ...
    assert main(sim) == 0  # ... and does not block the next run
    assert (out / "scene.json").is_file() and not lock_path(out).exists()


def test_every_writer_takes_the_lock(scene, scene_dir, tmp_path):
    from tpmvs.capture.ingest import ingest_capture
    from tpmvs.evaluate import evaluate_run
    from tpmvs.evaluate.benchmark import run_benchmark

    out = tmp_path / "out"
    holder = _holder(out)
    try:
        calls = [
            lambda: reconstruct(scene, out, tiny()),
            lambda: evaluate_run(out, scene_dir),
            lambda: ingest_capture(tmp_path / "capture", out),
            lambda: run_benchmark(["sphere"], ["tpmvs"], out, preset="tiny"),
        ]
        for call in calls:
            with pytest.raises(SceneError, match="in use by another tpmvs process"):
                call()
        assert not out.exists()  # refused before any work
    finally:
        holder.kill()
        holder.wait()


def test_lock_is_reentrant_in_one_thread(tmp_path):
    with folder_lock(tmp_path / "a") as p, folder_lock(tmp_path / "a") as q:
        assert p == q and p.exists()
    assert not p.exists()


# ---------------------------------------------------------------- determinism


def test_same_scene_config_seed_give_the_same_mesh_bitwise(scene, tmp_path):
    a = reconstruct(scene, tmp_path / "a", tiny())
    b = reconstruct(scene, tmp_path / "b", tiny())
    c = reconstruct(scene, tmp_path / "c", tiny(seed=1))
    va, vb, vc = (trimesh.load(r.mesh_path).vertices for r in (a, b, c))
    assert va.shape == vb.shape and np.array_equal(va, vb)
    assert va.shape != vc.shape or not np.array_equal(va, vc)  # the seed matters
    env = json.loads((tmp_path / "a" / "config.json").read_text())["environment"]
    assert env["torch"] == torch.__version__ and env["numpy"] == np.__version__
    assert env["seed"] == 0 and env["device"] == "cpu" and env["torch_threads"] == 1
    for key in ("tpmvs", "python", "platform"):
        assert env[key]


# ---------------------------------------------------------------- disk faults

_LIMITED = textwrap.dedent(
    """
    import resource, signal, sys
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writes past the limit raise EFBIG
    limit = int(sys.argv[1])
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    from tpmvs.cli.main import main
    sys.exit(main(sys.argv[2:]))
    """
)


def _run_limited(limit: int, *argv: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-c", _LIMITED, str(limit), *argv],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )


def _hidden(folder: Path) -> list[str]:
    return [p.name for p in folder.rglob(".*") if not p.name.endswith(".lock")]


def test_full_disk_during_simulate_leaves_no_scene(tmp_path):
    out = tmp_path / "scene"
    r = _run_limited(4000, "simulate", "sphere", str(out), "--views", "3", "--quiet")
    assert r.returncode == 1
    _one_error_line(r.stderr, "simulate", str(out), "cannot be written", "left unchanged")
    assert not out.exists() and _hidden(tmp_path) == []


def test_full_disk_during_reconstruct_leaves_nothing_taken_for_complete(
    scene_dir, tiny_json, tmp_path, capsys
):
    out = tmp_path / "run"
    args = ["reconstruct", str(scene_dir), str(out), "--config", str(tiny_json), "--no-progress"]
    r = _run_limited(16_000, *args, "--epochs", "1")  # config.json fits, the checkpoint not
    assert r.returncode == 1
    _one_error_line(r.stderr, "reconstruct", "latest.pt", "File too large")
    assert (out / "config.json").is_file()
    assert not (out / "mesh.ply").exists() and not (out / "checkpoints" / "latest.pt").exists()
    assert _hidden(out) == []
    assert main([*args, "--resume"]) == 1  # no half checkpoint to resume from
    _one_error_line(capsys.readouterr().err, "reconstruct", "no checkpoint to resume from")


def test_full_disk_during_evaluate_writes_no_metrics(scene_dir, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    shutil.copy(scene_dir / "gt" / "mesh.ply", out / "mesh.ply")
    r = _run_limited(2000, "evaluate", str(out), str(scene_dir), "--points", "500")
    assert r.returncode == 1  # the first error map PNG fails, before metrics.json
    _one_error_line(r.stderr, "evaluate", "normal_error_000.png", "File too large")
    assert not (out / "metrics.json").exists() and _hidden(out) == []


def test_full_disk_during_benchmark_leaves_nothing_resume_would_reuse(tmp_path):
    out = tmp_path / "bench"
    bench = ["benchmark", "--preset", "tiny", "--objects", "sphere", "--methods", "tpmvs"]
    r = _run_limited(4000, *bench, "--out", str(out), "--epochs", "1", "--no-figure")
    assert r.returncode == 1
    _one_error_line(r.stderr, "benchmark", "cannot be written", "disk is full")
    assert not (out / "results.csv").exists() and not list(out.rglob("metrics.json"))
    assert not list(out.rglob("scene.json")) and _hidden(out) == []


def _unwritable(tmp_path: Path) -> Path:
    """A folder no one can write into: chmod for a normal user; root ignores
    permissions, so there a path below a regular file."""
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        return ro / "out"
    (tmp_path / "file").write_text("a file, not a folder")
    return tmp_path / "file" / "out"


@pytest.mark.parametrize("command", ["simulate", "reconstruct", "evaluate", "benchmark", "ingest"])
def test_unwritable_out_gives_one_error_line(command, scene_dir, tiny_json, tmp_path, capsys):
    out = _unwritable(tmp_path)
    argv = {
        "simulate": ["simulate", "sphere", str(out), "--views", "3", "--quiet"],
        "reconstruct": ["reconstruct", str(scene_dir), str(out), "--config", str(tiny_json)],
        "evaluate": ["evaluate", str(out), str(scene_dir)],
        "benchmark": ["benchmark", "--preset", "tiny", "--out", str(out)],
        "ingest": ["ingest", str(tmp_path / "capture"), str(out)],
    }[command]
    assert main(argv) == 1
    _one_error_line(capsys.readouterr().err, command, str(out.parent))


# ---------------------------------------------------------------- oversized input


def test_thousands_of_huge_views_are_refused_before_reading(scene_dir, tmp_path, monkeypatch):
    root = shutil.copytree(scene_dir, tmp_path / "scene")
    meta = json.loads((root / "scene.json").read_text())
    meta["modalities"]["thermal"].update(views=5000, width=8000, height=6000)
    (root / "scene.json").write_text(json.dumps(meta))
    with pytest.raises(SceneError, match=r"5000 views 8000x6000\) would need about .* GiB"):
        load_scene(root)
    monkeypatch.setenv("TPMVS_MAX_MEMORY_GB", "1e-6")  # the bound is overridable
    with pytest.raises(SceneError, match=r"limit of 0.0 MiB \(\$TPMVS_MAX_MEMORY_GB\)"):
        load_scene(scene_dir)
    monkeypatch.setenv("TPMVS_MAX_MEMORY_GB", "64")
    assert load_scene(scene_dir).thermal.n_views == 4


def _png_header(path: Path, w: int, h: int) -> None:
    """The first 33 bytes of a w x h 8-bit grey PNG (no pixel data follows)."""
    import struct
    import zlib

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    chunk = b"IHDR" + ihdr
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + chunk + struct.pack(">I", zlib.crc32(chunk))
    )


def test_an_image_far_larger_than_the_camera_is_refused_from_its_header(
    scene_dir, tmp_path, capsys
):
    root = shutil.copytree(scene_dir, tmp_path / "scene")
    _png_header(root / "thermal" / "masks" / "001.png", 60_000, 50_000)
    assert main(["validate", str(root)]) == 1
    err = capsys.readouterr()
    assert "is 60000x50000 pixels, scene.json says 48x36 (refused before decoding)" in (
        err.out + err.err
    )
    from tpmvs.capture.layout import read_image

    _png_header(tmp_path / "frame.png", 20_000, 10_000)
    with pytest.raises(SceneError, match="200 Mpx, more than the 100 Mpx allowed"):
        read_image(tmp_path / "frame.png")


def test_simulate_refuses_a_capture_that_cannot_fit_in_memory(tmp_path, capsys):
    out = tmp_path / "big"
    argv = ["simulate", "sphere", str(out), "--views", "5000", "--resolution", "8000", "6000"]
    assert main(argv) == 1
    _one_error_line(capsys.readouterr().err, "simulate", "GiB of memory", "TPMVS_MAX_MEMORY_GB")
    assert not out.exists()


# ---------------------------------------------------------------- JSON limits


def _naive_depth(v) -> int:
    if isinstance(v, dict):
        return 1 + max((_naive_depth(x) for x in v.values()), default=0)
    if isinstance(v, list):
        return 1 + max((_naive_depth(x) for x in v), default=0)
    return 0


@pytest.mark.parametrize(
    "value", [1, [], {}, [[1], {"a": [2, {"b": "[[[{"}]}], {"k]": '}\\"[', "z": [[[[]]]]}]
)
def test_nesting_depth_matches_a_recursive_count(value):
    assert nesting_depth(json.dumps(value).encode()) == _naive_depth(value)


def test_json_limits_name_the_file(tmp_path):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(SceneError, match=f"nested 100000 deep, more than the limit of {MAX_DEPTH}"):
        read_json(deep, expect=None)
    big = tmp_path / "big.json"
    with open(big, "wb") as f:
        f.truncate(40 * 2**20)  # sparse: no 40 MB written
    with pytest.raises(SceneError, match=r"big.json: is 40.0 MiB, more than the 32 MiB"):
        read_json(big)
    (tmp_path / "latin1.json").write_bytes(b'{"a": "\xe9"}')
    with pytest.raises(SceneError, match="is not UTF-8"):
        read_json(tmp_path / "latin1.json")
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(SceneError, match="must hold a JSON object, got list"):
        read_json(tmp_path / "list.json")
