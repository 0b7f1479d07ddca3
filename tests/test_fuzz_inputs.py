"""Property-based fuzz of the files and options users pass around: ``scene.json``,
``capture.json``, ``cameras.npz`` and the ``--set KEY=VALUE`` parser.

The property: any input is either accepted or refused with a tpmvs error (never
another exception, so never a traceback at the CLI) whose one-line message names
the file and, for a mutated field, the field.
"""

from __future__ import annotations

import copy
import io
import json
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tpmvs.capture.layout import load_capture
from tpmvs.data import load_scene, write_scene
from tpmvs.errors import InputError, SceneError, TpmvsError
from tpmvs.recon.config import TrainConfig, preset, with_overrides
from tpmvs.recon.synthetic import sphere_scene

DEEP = int(os.environ.get("TPMVS_FUZZ_EXAMPLES", 0))  # e.g. 2000 for a deep local search
FUZZ = settings(
    max_examples=DEEP or 40,
    deadline=None,
    derandomize=not DEEP,  # CI: the same 40 examples in every run
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**6), 10**12)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=6),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner, max_size=3)
    ),
    max_leaves=6,
)


def _paths(doc, prefix=()) -> list[tuple]:
    """Every key path of a JSON document (list indices included)."""
    out = []
    items = (
        doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    )
    for k, v in items:
        out.append((*prefix, k))
        out.extend(_paths(v, (*prefix, k)))
    return out


def _mutate(doc, path: tuple, value, delete: bool):
    doc = copy.deepcopy(doc)
    node = doc
    for k in path[:-1]:
        node = node[k]
    if delete and isinstance(node, dict):
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


def _check_message(e: TpmvsError, root: Path, path: tuple = ()) -> None:
    msg = str(e)
    assert msg and "\n" not in msg.strip(), msg
    if isinstance(e, SceneError):
        assert Path(root) in (e.path, *e.path.parents), msg  # names a file of the folder
    named = [str(k) for k in path if isinstance(k, str)]
    if named and isinstance(e, SceneError) and e.path.suffix == ".json":
        # a fault in the mutated entry names one of the keys leading to it
        generic = ("JSON", "format", "modalit", "is not a file")
        assert any(k in msg for k in named) or any(g in msg for g in generic), (path, msg)


# ------------------------------------------------------------------ scene.json


@pytest.fixture(scope="module")
def scene_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("fuzz") / "scene"
    write_scene(root, sphere_scene(n_views=3, width=32, height=24))
    return root


@pytest.fixture(scope="module")
def scene_json(scene_root):
    return json.loads((scene_root / "scene.json").read_text())


def _load(root: Path, path: tuple = ()) -> None:
    try:
        load_scene(root)
    except TpmvsError as e:
        _check_message(e, root, path)


@FUZZ
@given(data=st.data())
def test_scene_json_mutations(scene_root, scene_json, data):
    path = data.draw(st.sampled_from(_paths(scene_json)))
    doc = _mutate(scene_json, path, data.draw(json_values), data.draw(st.booleans()))
    text = json.dumps(doc)
    try:
        (scene_root / "scene.json").write_text(text)
        _load(scene_root, path)
    finally:
        (scene_root / "scene.json").write_text(json.dumps(scene_json))


@FUZZ
@given(raw=st.binary(max_size=200) | st.text(max_size=200).map(str.encode))
def test_scene_json_garbage(scene_root, scene_json, raw):
    try:
        (scene_root / "scene.json").write_bytes(raw)
        _load(scene_root)
    finally:
        (scene_root / "scene.json").write_text(json.dumps(scene_json))


# ------------------------------------------------------------------ cameras.npz

array_dtypes = st.sampled_from(["float64", "float32", "int64", "bool", "complex128", "<U3"])
arrays = array_dtypes.flatmap(
    lambda dt: hnp.arrays(
        dt,
        st.sampled_from([(4, 4), (3, 4), (4,), (), (2, 4, 4), (0, 4)]),
        elements=None if dt != "float64" else st.floats(allow_nan=True, allow_infinity=True),
    )
)
camera_keys = st.sampled_from(
    [f"world_mat_{i}" for i in range(4)] + [f"scale_mat_{i}" for i in range(3)] + ["x"]
)


@FUZZ
@given(data=st.data())
def test_cameras_npz_mutations(scene_root, data):
    p = scene_root / "thermal" / "cameras.npz"
    good = p.read_bytes()
    with np.load(io.BytesIO(good)) as z:
        cams = {k: z[k] for k in z.files}
    for _ in range(data.draw(st.integers(1, 3))):
        key = data.draw(camera_keys)
        if data.draw(st.booleans()) and key in cams:
            del cams[key]
        else:
            cams[key] = data.draw(arrays)
    try:
        np.savez(p, **cams)
        if data.draw(st.booleans()):  # or a truncated / corrupted file
            raw = bytearray(p.read_bytes())
            cut = data.draw(st.integers(0, len(raw)))
            p.write_bytes(bytes(raw[:cut]) + data.draw(st.binary(max_size=16)))
        try:
            load_scene(scene_root)
        except TpmvsError as e:
            _check_message(e, scene_root)
            assert isinstance(e, SceneError)
    finally:
        p.write_bytes(good)


def test_a_pickled_object_array_in_cameras_npz_is_refused(scene_root):
    p = scene_root / "thermal" / "cameras.npz"
    good = p.read_bytes()
    try:
        with np.load(io.BytesIO(good)) as z:
            cams = {k: z[k] for k in z.files}
        cams["world_mat_0"] = np.array([{"a": 1}], dtype=object)  # stored as a pickle
        np.savez(p, **cams)
        with pytest.raises(SceneError, match=r"cameras.npz: cannot be read as .npz.*allow_pickle"):
            load_scene(scene_root)
    finally:
        p.write_bytes(good)


def test_found_by_the_fuzz_cameras_npz(scene_root):
    """Matrices the fuzz once turned into NumPy tracebacks: strings, complex
    numbers, and a matrix too extreme to decompose (LinAlgError)."""
    p = scene_root / "thermal" / "cameras.npz"
    good = p.read_bytes()
    huge = np.zeros((4, 4))
    huge[0, 0], huge[0, 2], huge[1, 0], huge[2, 1] = 2.25e15, 0.25, 1.03e253, 6.97e55
    try:
        for bad, match in (
            (np.full((4, 4), "a"), "world_mat_0 must hold real numbers"),
            (np.eye(4) * (1 + 1j), "world_mat_0 must hold real numbers"),
            (huge, "world_mat_0: (not a usable camera matrix|its left 3x3 block is singular)"),
        ):
            with np.load(io.BytesIO(good)) as z:
                cams = {k: z[k] for k in z.files}
            cams["world_mat_0"] = bad
            np.savez(p, **cams)
            with pytest.raises(SceneError, match=match):
                load_scene(scene_root)
    finally:
        p.write_bytes(good)


# ------------------------------------------------------------------ capture.json


@pytest.fixture(scope="module")
def capture_root(tmp_path_factory):
    from tpmvs.capture.synthetic import MARKERS, THERMAL_BOARD, VISIBLE_BOARD

    root = tmp_path_factory.mktemp("fuzz") / "capture"
    for i in range(2):
        (root / "views" / f"{i:03d}").mkdir(parents=True)
    meta = {
        "format": "tpmvs-capture/1",
        "units": "m",
        "views": 2,
        "thermal": {
            "kind": "angles",
            "polarizer_angles_deg": [0, 45, 90, 135],
            "extinction_ratio": 20.0,
            "image_units": "counts",
            "calibration_board": THERMAL_BOARD.to_dict(),
        },
        "visible": {"kind": "intensity", "calibration_board": VISIBLE_BOARD.to_dict(), "bits": 8},
        "stereo_board": THERMAL_BOARD.to_dict(),
        "markers": dict(MARKERS.__dict__),
        "bounding_sphere": {"center": [0, 0, 0.1], "radius": 0.05},
        "poses": "aruco",
    }
    (root / "capture.json").write_text(json.dumps(meta))
    load_capture(root)  # the unmutated document is valid
    return root, meta


@FUZZ
@given(data=st.data())
def test_capture_json_mutations(capture_root, data):
    root, meta = capture_root
    path = data.draw(st.sampled_from(_paths(meta)))
    doc = _mutate(meta, path, data.draw(json_values), data.draw(st.booleans()))
    try:
        (root / "capture.json").write_text(json.dumps(doc))
        try:
            load_capture(root)
        except TpmvsError as e:
            _check_message(e, root, path)
    finally:
        (root / "capture.json").write_text(json.dumps(meta))


# ------------------------------------------------------------------ --set


def _config_keys(d: dict, prefix: str = "") -> list[str]:
    out = []
    for k, v in d.items():
        out.append(prefix + k)
        if isinstance(v, dict):
            out.extend(_config_keys(v, f"{prefix}{k}."))
    return out


CONFIG_KEYS = _config_keys(TrainConfig().to_dict())
set_values = json_values.map(json.dumps) | st.text(max_size=12)
set_items = st.tuples(st.sampled_from(CONFIG_KEYS) | st.text(max_size=8), set_values).map(
    "=".join
) | st.text(max_size=16)


@FUZZ
@given(items=st.lists(set_items, min_size=1, max_size=4))
def test_set_parser(items):
    try:
        cfg = with_overrides(preset("fast"), items)
    except InputError as e:
        msg = str(e)
        assert "\n" not in msg and (msg.startswith("--set") or msg.startswith("config")), msg
        return
    assert isinstance(cfg, TrainConfig)
    json.dumps(cfg.to_dict(), allow_nan=False)  # what config.json will hold
