"""Baselines: MVAS's π/2-ambiguous TSC and IDR's rendering network and loss,
against naive references, identities and gradcheck; registry and a smoke run."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tpmvs.baselines import (
    IDRMethod,
    MVASMethod,
    RenderingNetwork,
    ambiguous_tsc_loss,
    normalise_intensity,
    photometric_l1,
)
from tpmvs.errors import InputError
from tpmvs.recon.losses import projected_tangents, tsc_loss
from tpmvs.recon.methods import METHODS, make_method


def random_views(n_views: int, seed: int = 0) -> torch.Tensor:
    from scipy.spatial.transform import Rotation

    return torch.as_tensor(Rotation.random(n_views, random_state=seed).as_matrix())


def true_azimuths(normals: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    n_cam = torch.einsum("vij,pj->pvi", R, normals)
    return torch.atan2(n_cam[..., 1], n_cam[..., 0]) % torch.pi


def test_ambiguous_tsc_matches_naive_min_and_weights():
    g = torch.Generator().manual_seed(0)
    P, V = 7, 5
    n = torch.nn.functional.normalize(torch.randn(P, 3, generator=g, dtype=torch.float64), dim=1)
    R = random_views(V)
    phi = torch.rand(P, V, generator=g, dtype=torch.float64) * torch.pi
    vis = torch.rand(P, V, generator=g) > 0.3
    vis[0] = False  # a point no view sees is left out
    w = torch.rand(P, V, generator=g, dtype=torch.float64)
    got = ambiguous_tsc_loss(n, phi, R, vis, w)
    per_point = []
    for p in range(P):
        num = den = 0.0
        for v in range(V):
            r1, r2 = R[v, 0], R[v, 1]
            e = []
            for a in (phi[p, v], phi[p, v] + np.pi / 2):
                t = torch.sin(a) * r1 - torch.cos(a) * r2
                e.append(float(n[p] @ t) ** 2)
            if vis[p, v]:
                num += float(w[p, v]) * min(e)
                den += float(w[p, v])
        if den > 0:
            per_point.append(num / den)
    assert float(got) == pytest.approx(np.mean(per_point), rel=1e-12)


def test_ambiguous_tsc_accepts_either_branch_and_tsc_does_not():
    g = torch.Generator().manual_seed(1)
    P, V = 50, 6
    n = torch.nn.functional.normalize(torch.randn(P, 3, generator=g, dtype=torch.float64), dim=1)
    R = random_views(V, seed=1)
    phi = true_azimuths(n, R)
    flip = (torch.rand(P, V, generator=g) > 0.5).double()  # specular-dominated views
    phi_obs = (phi + flip * torch.pi / 2) % torch.pi
    vis = torch.ones(P, V, dtype=torch.bool)
    assert float(ambiguous_tsc_loss(n, phi_obs, R, vis)) < 1e-24
    assert float(tsc_loss(n, projected_tangents(phi_obs, R), vis)) > 1e-2
    # invariance: shifting any view's AoLP by π/2 leaves the MVAS loss unchanged
    phi_rand = torch.rand(P, V, generator=g, dtype=torch.float64) * torch.pi
    a = ambiguous_tsc_loss(n, phi_rand, R, vis)
    b = ambiguous_tsc_loss(n, phi_rand + flip * torch.pi / 2, R, vis)
    assert float(a) == pytest.approx(float(b), rel=1e-12)
    assert float(ambiguous_tsc_loss(n, phi_rand, R, torch.zeros_like(vis))) == 0.0


def test_ambiguous_tsc_gradcheck():
    g = torch.Generator().manual_seed(2)
    n = torch.randn(4, 3, generator=g, dtype=torch.float64, requires_grad=True)
    R = random_views(3, seed=2)
    phi = torch.rand(4, 3, generator=g, dtype=torch.float64) * torch.pi
    vis = torch.ones(4, 3, dtype=torch.bool)
    assert torch.autograd.gradcheck(lambda x: ambiguous_tsc_loss(x, phi, R, vis), (n,))


def test_rendering_network_shapes_range_and_gradients():
    torch.manual_seed(0)
    net = RenderingNetwork(feature_dim=16, width=32, depth=4)
    N = 10
    x, g, f = torch.randn(N, 3), torch.randn(N, 3, requires_grad=True), torch.randn(N, 16)
    d = torch.nn.functional.normalize(torch.randn(N, 3), dim=1)
    out = net(x, g, d, f)
    assert out.shape == (N, 1) and bool((out.abs() <= 1).all())
    # IDR input: point (3) + encoded view dir (3 * 9) + gradient (3) + features
    first = net.layers[0]
    assert first.weight.shape[1] == 3 + 27 + 3 + 16
    out.sum().backward()
    assert g.grad is not None and float(g.grad.abs().sum()) > 0


def test_normalise_intensity_and_l1():
    s0 = np.linspace(10.0, 20.0, 101).reshape(1, 1, 101)
    masks = np.ones_like(s0, bool)
    out = normalise_intensity(s0, masks, 0.0, 100.0)
    np.testing.assert_allclose(out, np.linspace(-1, 1, 101).reshape(1, 1, 101), atol=1e-12)
    clipped = normalise_intensity(s0, masks)  # 1st/99th percentiles to ±1, clipped beyond
    assert clipped.min() == -1.0 and clipped.max() == 1.0
    assert (clipped == 1.0).sum() == 2
    with pytest.raises(InputError, match="s0"):
        normalise_intensity(np.ones((1, 2, 2)), np.ones((1, 2, 2), bool))
    p, t = torch.tensor([0.1, -0.5, 0.9]), torch.tensor([0.0, 0.5, 1.0])
    assert float(photometric_l1(p, t, 6)) == pytest.approx((0.1 + 1.0 + 0.1) / 6)
    assert float(photometric_l1(p[:0], t[:0], 6)) == 0.0


def test_registry_holds_both_baselines():
    assert isinstance(make_method("mvas"), MVASMethod)
    assert isinstance(make_method("idr"), IDRMethod)
    assert METHODS["mvas"].needs_visibility and not METHODS["idr"].needs_visibility
    assert METHODS["idr"].feature_dim == 256


@pytest.mark.slow
@pytest.mark.parametrize("method", ["mvas", "idr"])
def test_baseline_trains_a_few_steps(method, tmp_path):
    from tpmvs.recon.config import preset
    from tpmvs.recon.synthetic import sphere_scene
    from tpmvs.recon.trainer import reconstruct

    scene = sphere_scene(n_views=4, width=32, height=24)
    m = scene.thermal
    m.stokes[..., 0] = np.where(m.masks, 1.0 + 3.0 * np.abs(m.stokes[..., 1]), 0.0)
    cfg = preset("small").replace(
        method=method, epochs=1, steps_per_epoch=3, batch_pixels=128, eikonal_points=64,
        mesh_resolution=32, normal_maps=False, progress=False, device="cpu",
    )  # fmt: skip
    res = reconstruct(scene, tmp_path / method, cfg)
    assert res.steps == 3 and (tmp_path / method / "mesh.ply").is_file()
    key = "tsc" if method == "mvas" else "photometric"
    assert all(np.isfinite(h[key]) for h in res.history) and res.history
