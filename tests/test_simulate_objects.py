"""Built-in objects and mesh loading: watertight, z-up, on the table, the right size."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from tpmvs.errors import InputError, SceneError
from tpmvs.simulate import BUILTINS, builtin_mesh, load_object, part_ids
from tpmvs.simulate.objects import revolve

SHARED = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "meshes"


@pytest.mark.parametrize("name", BUILTINS)
def test_builtins_are_closed_outward_and_smooth(name):
    mesh = builtin_mesh(name)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume > 0  # outward normals
    # smooth: adjacent faces meet at small angles (no sharp rims for interpolated normals)
    assert np.percentile(np.degrees(mesh.face_adjacency_angles), 99) < 20


@pytest.mark.parametrize("name", BUILTINS)
def test_load_object_stands_on_the_table_with_the_requested_diagonal(name):
    mesh = load_object(name, size_m=0.2)
    lo, hi = mesh.bounds
    assert np.linalg.norm(hi - lo) == pytest.approx(0.2)
    assert lo[2] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose((lo + hi)[:2], 0, atol=1e-12)


def test_vase_has_concave_details_and_tumbler_has_two_parts():
    vase = builtin_mesh("vase")
    assert vase.convex_hull.volume > 1.15 * vase.volume
    tumbler = builtin_mesh("tumbler")
    parts = part_ids(tumbler)
    assert set(np.unique(parts)) == {0, 1}
    lid_z = tumbler.triangles_center[parts == 1, 2]
    assert lid_z.min() > tumbler.triangles_center[parts == 0, 2].max() - 0.05
    assert (part_ids(load_object("tumbler")) == parts).all()  # survives scaling


def test_bottle_neck_is_thin():
    b = builtin_mesh("bottle")
    z, r = b.vertices[:, 2], np.linalg.norm(b.vertices[:, :2], axis=1)
    assert r[(z > 0.85) & (z < 1.05)].max() < 0.3 * r[z < 0.5].max()


def test_revolve_of_a_semicircle_is_a_sphere():
    s = np.linspace(0, np.pi, 200)
    profile = np.stack([np.sin(s), -np.cos(s)], 1)
    profile[[0, -1], 0] = 0.0
    mesh = revolve(profile, n_theta=200)
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(4 / 3 * np.pi, rel=1e-3)
    with pytest.raises(InputError, match="profile"):
        revolve(np.array([[0.1, 0.0], [1.0, 0.5], [0.0, 1.0]]))


def test_y_up_file_is_turned_z_up(tmp_path):
    box = trimesh.creation.box(extents=(0.1, 1.0, 0.2))  # tallest along y
    path = tmp_path / "tall.obj"
    box.export(path)
    lo, hi = load_object(path, size_m=1.0).bounds
    ext = hi - lo
    assert ext[2] == pytest.approx(ext.max()) and ext[1] == pytest.approx(0.2 / 1.0 * ext[2])
    lo, hi = load_object(path, size_m=1.0, up="z").bounds
    assert (hi - lo)[1] == pytest.approx((hi - lo).max())


def test_bad_mesh_inputs_name_the_file(tmp_path):
    with pytest.raises(SceneError, match=r"missing\.obj"):
        load_object(tmp_path / "missing.obj")
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\n")
    with pytest.raises(SceneError, match=r"empty\.obj"):
        load_object(empty)
    notes = tmp_path / "notes.txt"
    notes.write_text("hello")
    with pytest.raises(SceneError, match="not a mesh file"):
        load_object(notes)
    with pytest.raises(InputError, match="teapot"):
        load_object("teapot")
    with pytest.raises(InputError, match="size_m"):
        load_object("sphere", size_m=0.0)


@pytest.mark.skipif(not (SHARED / "fuze_bottle.obj").is_file(), reason="../shared/data absent")
def test_shared_real_meshes_load():
    # fuze_bottle.obj is stored z-up (unlike the other shared OBJ files)
    mesh = load_object(SHARED / "fuze_bottle.obj", size_m=0.15, up="z")
    ext = mesh.bounds[1] - mesh.bounds[0]
    assert ext[2] == ext.max()  # a bottle stands tall
    bunny = load_object(SHARED / "bunny.obj", size_m=0.15)
    assert bunny.is_watertight and np.linalg.norm(np.ptp(bunny.bounds, 0)) == pytest.approx(0.15)


def test_coarse_mesh_is_made_smooth_and_fine_meshes_are_left_alone(tmp_path):
    """A mesh whose facets span pixels is Loop-subdivided (the simulator's interpolated
    normals then belong to its geometry); a fine mesh comes back vertex for vertex."""
    from tpmvs.simulate.objects import DEFAULT_PX_PER_DIAG, smooth_coarse_mesh

    coarse = trimesh.creation.icosphere(subdivisions=1)  # 80 faces: ~30 px per edge
    path = tmp_path / "ico.obj"
    coarse.export(path)
    m = load_object(path, up="z")
    diag = float(np.linalg.norm(m.bounds[1] - m.bounds[0]))
    edge_px = np.median(m.edges_unique_length) / (diag / DEFAULT_PX_PER_DIAG)
    assert len(m.faces) > 16 * len(coarse.faces) and edge_px <= 2.0
    assert m.is_watertight and len(part_ids(m)) == len(m.faces)
    # the subdivided icosphere is round: its vertices lie at one radius within 2 %
    centre = 0.5 * (m.bounds[0] + m.bounds[1])
    r = np.linalg.norm(m.vertices - centre, axis=1)
    assert r.std() / r.mean() < 0.02
    # adjacent facets turn by little: the interpolated normals match the geometry
    assert np.degrees(m.face_adjacency_angles).max() < 10
    kept = load_object(path, up="z", max_edge_px=None)
    assert len(kept.faces) == len(coarse.faces)
    fine = builtin_mesh("vase")
    assert smooth_coarse_mesh(fine, 2.0) is fine
    with pytest.raises(InputError, match="max_edge_px"):
        smooth_coarse_mesh(fine, 0.0)


def test_simulate_says_when_it_smooths_a_coarse_mesh(tmp_path, capsys):
    from tpmvs.cli.main import main

    path = tmp_path / "ico.obj"
    trimesh.creation.icosphere(subdivisions=1).export(path)
    small = ["--views", "1", "--resolution", "16", "16"]
    assert main(["simulate", str(path), str(tmp_path / "a"), "--up", "z", *small]) == 0
    said = capsys.readouterr().out
    assert "has 80 faces" in said and "Loop-subdivided" in said and "--max-edge-px 0" in said
    faces = len(trimesh.load(tmp_path / "a" / "gt" / "mesh.ply").faces)
    assert faces > 16 * 80
    argv = ["simulate", str(path), str(tmp_path / "b"), "--up", "z", "--max-edge-px", "0"]
    assert main([*argv, *small]) == 0
    assert "Loop-subdivided" not in capsys.readouterr().out
    assert len(trimesh.load(tmp_path / "b" / "gt" / "mesh.ply").faces) == 80
