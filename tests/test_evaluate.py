"""tpmvs.evaluate: surface distances, Chamfer/F-score and ICP, each against a
naive reference written here or a closed form."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from tpmvs.errors import InputError, SceneError
from tpmvs.evaluate import (
    align_meshes,
    chamfer,
    closest_point_on_triangles,
    icp_align,
    load_mesh,
    point_to_surface,
    sample_surface,
)


def bumpy_sphere(subdivisions: int = 3) -> trimesh.Trimesh:
    """A smooth blob with no symmetry, so that ICP has one answer."""
    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = m.vertices
    r = 1 + 0.15 * np.sin(2 * v[:, 0] + 1) * np.cos(3 * v[:, 1]) + 0.1 * v[:, 2] ** 3
    return trimesh.Trimesh(v * r[:, None], m.faces, process=False)


def naive_point_triangle(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    """Distance by cases: the plane projection if it falls inside, else the
    nearest of the three clamped edge projections."""
    n = np.cross(b - a, c - a)
    if np.linalg.norm(n) > 1e-12:
        n = n / np.linalg.norm(n)
        q = p - np.dot(p - a, n) * n
        # inside test: same-side of each edge
        s = [np.dot(np.cross(y - x, q - x), n) for x, y in ((a, b), (b, c), (c, a))]
        if min(s) >= 0:
            return float(np.linalg.norm(p - q))
    best = np.inf
    for x, y in ((a, b), (b, c), (c, a)):
        e = y - x
        u = np.clip(np.dot(p - x, e) / max(np.dot(e, e), 1e-300), 0, 1)
        best = min(best, np.linalg.norm(p - (x + u * e)))
    return float(best)


def test_closest_point_on_triangles_matches_naive_cases():
    rng = np.random.default_rng(1)
    p, a, b, c = (rng.normal(size=(400, 3)) * 2 for _ in range(4))
    c[:10] = a[:10] + 0.5 * (b[:10] - a[:10])  # degenerate (collinear) triangles
    q = closest_point_on_triangles(p, a, b, c)
    d = np.linalg.norm(q - p, axis=1)
    ref = np.array([naive_point_triangle(*x) for x in zip(p, a, b, c)])
    np.testing.assert_allclose(d, ref, rtol=1e-9, atol=1e-12)
    # the returned point lies in the triangle's plane (non-degenerate ones)
    n = np.cross(b - a, c - a)[10:]
    np.testing.assert_allclose(((q - a)[10:] * n).sum(1), 0, atol=1e-9)


def test_point_to_surface_equals_brute_force():
    mesh = bumpy_sphere(1)
    rng = np.random.default_rng(2)
    near = sample_surface(mesh, 150, seed=3)[0] + rng.normal(scale=0.02, size=(150, 3))
    far = rng.normal(size=(100, 3)) * 3  # inside, outside and far away
    pts = np.concatenate([near, far])
    d, q, f = point_to_surface(pts, mesh, k0=2)
    tri = mesh.triangles
    ref = np.array([min(naive_point_triangle(p, *t) for t in tri) for p in pts])
    np.testing.assert_allclose(d, ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(q - pts, axis=1), d, atol=1e-12)
    d_f = np.array([naive_point_triangle(p, *tri[j]) for p, j in zip(pts, f)])
    np.testing.assert_allclose(d_f, d, atol=1e-12)


def test_sample_surface_is_seeded_and_area_uniform():
    # two triangles of areas 1 and 3
    v = np.array([[0, 0, 0], [2, 0, 0], [0, 1, 0], [5, 0, 0], [8, 0, 0], [5, 2, 0]], float)
    mesh = trimesh.Trimesh(v, [[0, 1, 2], [3, 4, 5]], process=False)
    p1, f1 = sample_surface(mesh, 20_000, seed=7)
    p2, f2 = sample_surface(mesh, 20_000, seed=7)
    np.testing.assert_array_equal(p1, p2)
    frac = (f1 == 1).mean()
    assert abs(frac - 0.75) < 4 * np.sqrt(0.75 * 0.25 / 20_000)
    # uniform within the triangle: mean of the samples = centroid
    np.testing.assert_allclose(p1[f1 == 1].mean(0), v[3:].mean(0), atol=0.03)
    d, _, _ = point_to_surface(p1[:500], mesh)
    assert d.max() < 1e-12


def test_chamfer_concentric_spheres_closed_form():
    # Scaled copies of one polyhedron have parallel faces, so every sample is
    # (r2 - r1) * cos(face angle) away from the other surface; on a fine
    # icosphere cos ≈ 1 and the Chamfer distance is r2 - r1.
    a = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    b = trimesh.creation.icosphere(subdivisions=4, radius=1.05)
    res = chamfer(a, b, n_points=20_000, threshold=0.06)
    assert res.chamfer == pytest.approx(0.05, rel=2e-3)
    assert res.accuracy == pytest.approx(res.completeness, rel=2e-3)
    diag = np.linalg.norm(b.bounds[1] - b.bounds[0])
    assert res.chamfer_rel == pytest.approx(res.chamfer / diag, rel=1e-12)
    assert (res.precision, res.recall, res.fscore) == (1.0, 1.0, 1.0)
    tight = chamfer(a, b, n_points=5000, threshold=0.04)
    assert (tight.precision, tight.recall, tight.fscore) == (0.0, 0.0, 0.0)


def test_chamfer_assembly_matches_naive_reference():
    pred, gt = bumpy_sphere(1), trimesh.creation.icosphere(subdivisions=1, radius=1.1)
    n, seed, tau = 120, 5, 0.12
    res = chamfer(pred, gt, n_points=n, threshold=tau, seed=seed)
    pp, _ = sample_surface(pred, n, seed)
    pg, _ = sample_surface(gt, n, seed + 1)
    d_acc = np.array([min(naive_point_triangle(p, *t) for t in gt.triangles) for p in pp])
    d_comp = np.array([min(naive_point_triangle(p, *t) for t in pred.triangles) for p in pg])
    assert res.chamfer == pytest.approx(0.5 * (d_acc.mean() + d_comp.mean()), rel=1e-9)
    prec, rec = (d_acc <= tau).mean(), (d_comp <= tau).mean()
    assert res.precision == pytest.approx(prec) and res.recall == pytest.approx(rec)
    assert res.fscore == pytest.approx(2 * prec * rec / (prec + rec))
    assert 0 < res.fscore < 1  # the threshold splits the samples: a real check


@pytest.mark.parametrize("method", ["point_to_point", "point_to_plane"])
def test_icp_recovers_a_known_rigid_transform(method):
    target = bumpy_sphere(4)
    target.vertices = target.vertices * [1.6, 1.0, 0.6]  # elongated: point-to-point converges
    R = Rotation.from_rotvec(np.deg2rad(6.0) * np.array([1.0, 2.0, -1.0]) / np.sqrt(6)).as_matrix()
    t = np.array([0.04, -0.03, 0.02])
    source = target.copy()
    source.vertices = target.vertices @ R.T + t
    al = icp_align(source, target, n_points=8000, method=method, max_iterations=300)
    moved = al.apply(source.vertices)
    err = np.linalg.norm(moved - target.vertices, axis=1).max()
    assert err < 3e-3, f"{method}: max vertex error {err:.2e}"
    np.testing.assert_allclose(al.R, R.T, atol=2e-3)
    assert al.scale == 1.0 and al.kind == "icp"
    assert al.to_dict()["rotation_deg"] == pytest.approx(6.0, abs=0.1)


def test_icp_with_scale_and_none():
    target = bumpy_sphere(4)
    target.vertices = target.vertices * [1.6, 1.0, 0.6]
    source = target.copy()
    source.vertices = 1.05 * target.vertices + 0.01
    al = icp_align(source, target, n_points=8000, method="point_to_point", with_scale=True)
    assert al.scale == pytest.approx(1 / 1.05, rel=2e-3)
    assert np.linalg.norm(al.apply(source.vertices) - target.vertices, axis=1).max() < 4e-3
    none = align_meshes(source, target, "none")
    np.testing.assert_array_equal(none.matrix, np.eye(4))
    assert none.to_dict()["kind"] == "none"


def test_bad_input_names_the_fault(tmp_path):
    with pytest.raises(SceneError, match="not found"):
        load_mesh(tmp_path / "mesh.ply")
    (tmp_path / "bad.ply").write_text("not a mesh")
    with pytest.raises(SceneError, match=r"bad\.ply"):
        load_mesh(tmp_path / "bad.ply")
    empty = trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), int))
    with pytest.raises(InputError, match="pred_mesh"):
        chamfer(empty, bumpy_sphere(1))
    with pytest.raises(InputError, match="align"):
        align_meshes(bumpy_sphere(1), bumpy_sphere(1), "rigid")
    with pytest.raises(InputError, match="points"):
        point_to_surface(np.zeros((3, 2)), bumpy_sphere(1))
