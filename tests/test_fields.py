"""SDF fields: interface, SPEC §4 MLP (encoding, skip, geometric init), factory."""

from __future__ import annotations

import math

import pytest
import torch

from tpmvs.errors import InputError
from tpmvs.fields import (
    MLPSDF,
    AnalyticEllipsoid,
    AnalyticSphere,
    FieldConfig,
    SDFField,
    make_field,
)
from tpmvs.fields.encoding import encoded_dim, positional_encoding


def _shell(r: float, n: int = 500, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.nn.functional.normalize(torch.randn(n, 3, generator=g), dim=1) * r


def test_positional_encoding_matches_naive_layout():
    x = torch.randn(7, 3, dtype=torch.float64)
    enc = positional_encoding(x, 4)
    naive = [x]
    for k in range(4):
        naive += [torch.sin(2.0**k * x), torch.cos(2.0**k * x)]
    assert enc.shape == (7, encoded_dim(3, 4)) == (7, 27)
    torch.testing.assert_close(enc, torch.cat(naive, 1))
    torch.testing.assert_close(positional_encoding(x, 0), x)


@pytest.mark.parametrize("width,n_freqs", [(64, 6), (256, 10)])
def test_geometric_init_is_sphere_sdf(width, n_freqs):
    torch.manual_seed(0)
    f = MLPSDF(FieldConfig(width=width, n_freqs=n_freqs, init_radius=0.6))
    for r in (0.3, 0.6, 0.9):
        s, g = f.sdf_and_gradient(_shell(r), create_graph=False)
        assert abs(float(s.mean()) - (r - 0.6)) < 0.08, (r, float(s.mean()))
    _, g = f.sdf_and_gradient(_shell(0.6), create_graph=False)
    assert abs(float(g.norm(dim=1).mean()) - 1) < 0.02


def test_mlp_spec_architecture():
    f = MLPSDF(FieldConfig(width=512, n_freqs=10, feature_dim=5))
    lin = [m for m in f.modules() if isinstance(m, torch.nn.Linear)]
    assert len(lin) == 9  # 8 hidden layers of width 512 + output
    assert lin[0].in_features == 63  # 3 (1 + 2·10)
    assert lin[3].out_features == 512 - 63 and lin[4].in_features == 512  # skip into layer 4
    assert lin[-1].out_features == 6
    assert all(hasattr(m, "parametrizations") for m in lin)  # weight normalisation
    assert isinstance(f.act, torch.nn.Softplus) and f.act.beta == 100
    s, feat = f.sdf_and_feature(torch.zeros(4, 3))
    assert s.shape == (4,) and feat.shape == (4, 5)


def test_autograd_gradient_matches_finite_differences():
    torch.manual_seed(1)
    f = MLPSDF(FieldConfig(width=32, n_freqs=2)).double()
    x = torch.rand(6, 3, dtype=torch.float64) - 0.5
    _, g = f.sdf_and_gradient(x, create_graph=False)
    h = 1e-6
    for k in range(3):
        e = torch.zeros(3, dtype=torch.float64)
        e[k] = h
        fd = (f.sdf(x + e) - f.sdf(x - e)) / (2 * h)
        torch.testing.assert_close(g[:, k], fd.detach(), atol=1e-6, rtol=1e-6)


def test_gradient_graph_reaches_parameters():
    f = MLPSDF(FieldConfig(width=32, n_freqs=2))
    _, g = f.sdf_and_gradient(torch.rand(5, 3), create_graph=True)
    ((g.norm(dim=1) - 1) ** 2).mean().backward()
    grads = {n: p.grad for n, p in f.named_parameters()}
    assert grads["layers.0.parametrizations.weight.original1"].abs().sum() > 0
    assert grads["layers.8.parametrizations.weight.original1"].abs().sum() > 0
    assert grads["layers.8.bias"] is None  # a constant offset does not change ∇f


def test_analytic_fields():
    sph = AnalyticSphere(0.4, center=(0.1, 0, 0))
    x = torch.tensor([[0.1, 0, 0.4], [0.1, 0, 0.0], [1.1, 0, 0]], dtype=torch.float64)
    torch.testing.assert_close(sph.sdf(x), torch.tensor([0, -0.4, 0.6], dtype=torch.float64))
    a = torch.tensor([0.6, 0.45, 0.35], dtype=torch.float64)
    ell = AnalyticEllipsoid(tuple(a.tolist()))
    u = torch.nn.functional.normalize(torch.randn(50, 3, dtype=torch.float64), dim=1)
    assert float(ell.sdf(u * a).abs().max()) < 1e-12  # zero on the surface
    assert bool((ell.sdf(0.5 * u * a) < 0).all()) and bool((ell.sdf(2 * u * a) > 0).all())
    assert isinstance(sph, SDFField) and sph.feature_dim == 0


def test_make_field_kinds_and_errors():
    assert isinstance(make_field(FieldConfig(width=32, n_freqs=2)), MLPSDF)
    with pytest.raises(InputError, match=r"field\.kind"):
        make_field(FieldConfig(kind="voxels"))
    with pytest.raises(InputError, match="skip_in"):
        make_field(FieldConfig(width=32, depth=4, skip_in=(4,)))
    try:
        import tpmvs.fields.grid  # noqa: F401
    except ModuleNotFoundError:
        pytest.skip("tpmvs.fields.grid is not written yet")
    assert isinstance(make_field(FieldConfig(kind="grid")), SDFField)


def test_sphere_init_radius_option():
    f = MLPSDF(FieldConfig(width=64, n_freqs=4, init_radius=0.8))
    s = f.sdf(_shell(0.8)).detach()
    assert abs(float(s.mean())) < 0.02 and math.isfinite(float(s.std()))
