"""The dense-grid SDF field: sphere init, gradients vs autograd / finite differences /
gradcheck, coarse-to-fine, TV prior against a naive reference."""

from __future__ import annotations

import pytest
import torch

from tpmvs.errors import InputError
from tpmvs.fields import FieldConfig
from tpmvs.fields.grid import GridFieldConfig, GridSDF, make_grid_field


def _random_field(seed: int = 0, **kw) -> GridSDF:
    """A float64 field with non-trivial weights (the init is an exact sphere)."""
    torch.manual_seed(seed)
    cfg = GridFieldConfig(**{"n_levels": 3, "base_res": 5, "max_res": 17, "hidden": 16, **kw})
    f = GridSDF(cfg).double()
    with torch.no_grad():
        f.table.normal_(0, 0.3)
        for m in f.mlp:
            if isinstance(m, torch.nn.Linear):
                m.weight.normal_(0, 0.5)
                m.bias.normal_(0, 0.1)
    return f


def _points(n: int, seed: int = 1) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(n, 3, generator=g, dtype=torch.float64) * 2 - 1) * 0.95


def test_init_is_the_sphere():
    f = GridSDF(GridFieldConfig(init_radius=0.4)).double()
    x = _points(500)
    s, g = f.sdf_and_gradient(x)
    r = x.norm(dim=-1)
    torch.testing.assert_close(s, r - 0.4, atol=1e-12, rtol=0)
    torch.testing.assert_close(g, x / r[:, None], atol=1e-12, rtol=0)


@pytest.mark.parametrize(
    "kw", [{}, {"n_levels": 3, "max_res": 40, "hash_log2": 12}], ids=["dense", "hashed"]
)
def test_analytic_gradient_matches_autograd(kw):
    f = _random_field(feature_dim=3, **kw)
    assert f.hashed[-1] == ("hash_log2" in kw)
    x = _points(300)
    f.cfg.gradient = "autograd"
    s_ref, g_ref = f.sdf_and_gradient(x)
    f.cfg.gradient = "analytic"
    s, g = f.sdf_and_gradient(x)
    torch.testing.assert_close(s, s_ref, atol=1e-12, rtol=0)
    torch.testing.assert_close(g, g_ref, atol=1e-10, rtol=1e-10)


def test_gradient_matches_central_differences():
    f = _random_field()
    x = _points(200)
    _, g = f.sdf_and_gradient(x)
    h = 1e-6
    eye = torch.eye(3, dtype=x.dtype) * h
    fd = torch.stack([(f.sdf(x + eye[d]) - f.sdf(x - eye[d])) / (2 * h) for d in range(3)], -1)
    err = (g - fd).abs().max(dim=-1).values
    # a central difference straddling a cell face sees a kink: allow a rare outlier
    assert (err < 1e-5).float().mean() > 0.99


def test_fd_mode_close_to_analytic():
    f = _random_field(gradient="fd", fd_step=1e-5)
    x = _points(200)
    _, g_fd = f.sdf_and_gradient(x)
    f.cfg.gradient = "analytic"
    _, g = f.sdf_and_gradient(x)
    assert ((g - g_fd).abs().max(-1).values < 1e-3).float().mean() > 0.97


class _Eikonal(torch.nn.Module):
    """Eikonal loss of a field as a module, so that ``functional_call`` can swap
    the field's parameters for gradcheck's inputs."""

    def __init__(self, field: GridSDF) -> None:
        super().__init__()
        self.field = field

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s, g = self.field.sdf_and_gradient(x, create_graph=True)
        return ((g.norm(dim=-1) - 1) ** 2).sum() + s.pow(2).sum()


@pytest.mark.parametrize("mode", ["analytic", "autograd", "fd"])
def test_eikonal_backward_passes_gradcheck(mode):
    from torch.func import functional_call

    f = _random_field(n_levels=2, base_res=3, max_res=4, hidden=4, gradient=mode)
    loss = _Eikonal(f)
    x = _points(5)
    table = f.table.detach().clone().requires_grad_(True)
    w = f.mlp[0].weight.detach().clone().requires_grad_(True)

    def fn(table, w):
        return functional_call(loss, {"field.table": table, "field.mlp.0.weight": w}, (x,))

    assert torch.autograd.gradcheck(fn, (table, w), eps=1e-6, atol=1e-6)


def test_coarse_to_fine_enables_levels():
    f = _random_field(c2f_start=1, c2f_every=10)
    x = _points(50)
    assert f.active_levels == 1
    s0 = f.sdf(x)
    with torch.no_grad():  # perturb only the finest level
        start = int(f.offsets[2])
        f.table[start:] += 1.0
    torch.testing.assert_close(f.sdf(x), s0)  # not active yet
    f.set_step(25)
    assert f.active_levels == 3
    assert not torch.allclose(f.sdf(x), s0)


def test_tv_loss_matches_naive_reference():
    f = _random_field(n_levels=2, base_res=3, max_res=4)
    ref = 0.0
    for lvl, res in enumerate(f.resolutions):
        start = int(f.offsets[lvl])
        g = f.table[start : start + res**3].view(res, res, res, -1)
        for d in range(3):
            diffs = [(g.select(d, i + 1) - g.select(d, i)).pow(2).flatten() for i in range(res - 1)]
            ref = ref + torch.cat(diffs).mean() * res
    torch.testing.assert_close(f.tv_loss(), ref)
    with torch.no_grad():
        f.table.fill_(0.7)
    assert f.tv_loss().item() == 0.0


def test_bad_inputs_are_named():
    with pytest.raises(InputError, match="gradient"):
        GridSDF(GridFieldConfig(gradient="magic"))
    with pytest.raises(InputError, match="base_res"):
        GridSDF(GridFieldConfig(base_res=1))
    with pytest.raises(InputError, match="x"):
        GridSDF().sdf(torch.zeros(4, 2))


def test_make_field_dispatches_to_the_grid():
    from tpmvs.fields import FieldConfig, SDFField, make_field

    cfg = FieldConfig(kind="grid", init_radius=0.3, grid_options={"max_res": 32, "n_levels": 3})
    f = make_field(cfg)
    assert isinstance(f, GridSDF) and isinstance(f, SDFField)
    assert f.resolutions[-1] == 32 and len(f.resolutions) == 3
    assert abs(f.sdf(torch.zeros(1, 3)).item() + 0.3) < 1e-6
    with pytest.raises(InputError, match="grid_options"):
        make_grid_field(FieldConfig(kind="grid", grid_options={"max_resolution": 3}))


# ------------------------------------------------------------------ hashed levels


def _naive_encoding(f: GridSDF, x: torch.Tensor) -> torch.Tensor:
    """Trilinear features of one point, level by level, with the hash written out
    per vertex in Python integers (the oracle for ``GridSDF.encode``)."""
    b = f.cfg.bound
    out = []
    for lvl, res in enumerate(f.resolutions):
        rows = f.table[int(f.offsets[lvl]) :]
        u = [(float(c) + b) / (2 * b) * (res - 1) for c in x]
        i0 = [min(max(int(v // 1), 0), res - 2) for v in u]
        acc = torch.zeros(f.cfg.n_features, dtype=f.table.dtype)
        for di in (0, 1):
            for dj in (0, 1):
                for dk in (0, 1):
                    i, j, k = i0[0] + di, i0[1] + dj, i0[2] + dk
                    if f.hashed[lvl]:
                        row = (i * 1 ^ j * 2654435761 ^ k * 805459861) % 2**f.cfg.hash_log2
                    else:
                        row = i + res * (j + res * k)
                    w = 1.0
                    for d, c in zip((di, dj, dk), (0, 1, 2), strict=True):
                        frac = u[c] - i0[c]
                        w *= frac if d else 1 - frac
                    acc = acc + w * rows[row]
        out.append(acc)
    return torch.cat(out)


def test_hashed_levels_match_a_naive_reference():
    # levels 5, 11, 24 and 52 vertices per axis; with 2^12 rows the two finest hash
    f = _random_field(n_levels=4, base_res=5, max_res=52, hash_log2=12)
    assert f.hashed == [False, False, True, True]
    assert f.table.shape[0] == 5**3 + 11**3 + 2 * 2**12
    x = _points(25)
    enc = f.encode(x).detach()
    for n in range(len(x)):
        torch.testing.assert_close(enc[n], _naive_encoding(f, x[n]), atol=1e-12, rtol=0)


def test_a_hash_larger_than_every_level_is_the_dense_grid():
    x = _points(200)
    dense = _random_field(seed=3)
    roomy = _random_field(seed=3, hash_log2=16)  # 17^3 < 2^16: nothing hashed
    assert not any(roomy.hashed)
    torch.testing.assert_close(roomy.sdf(x), dense.sdf(x), atol=0, rtol=0)


def test_the_eikonal_backward_through_a_hashed_level_passes_gradcheck():
    from torch.func import functional_call

    small = _random_field(n_levels=2, base_res=3, max_res=20, hidden=4, hash_log2=12)
    assert small.hashed == [False, True]
    loss = _Eikonal(small)
    table = small.table.detach().clone().requires_grad_(True)
    pts = _points(4)

    def fn(table):
        return functional_call(loss, {"field.table": table}, (pts,))

    assert torch.autograd.gradcheck(fn, (table,), eps=1e-6, atol=1e-6)


def test_a_fine_grid_is_refused_dense_and_built_hashed():
    with pytest.raises(InputError, match="hash_log2"):  # the message says what to do
        GridSDF(GridFieldConfig(n_levels=6, max_res=512))
    f = GridSDF(GridFieldConfig(n_levels=6, max_res=512, hash_log2=19))
    assert f.resolutions[-1] == 512 and f.table.shape[0] <= 6 * 2**19
    tv = f.tv_loss().item()
    first_hashed = int(f.offsets[f.hashed.index(True)])
    with torch.no_grad():  # the hashed rows have no neighbours: TV leaves them out
        f.table[first_hashed:].normal_(0, 1.0)
    assert f.tv_loss().item() == tv
    x = _points(100).float()
    s, g = f.sdf_and_gradient(x)
    torch.testing.assert_close(s, x.norm(dim=-1) - f.cfg.init_radius)  # still the sphere


@pytest.mark.parametrize("name", ["max_res", "n_levels", "base_res", "hidden"])
def test_a_non_integer_size_is_named(name):
    with pytest.raises(InputError, match=name):
        GridSDF(GridFieldConfig(**{name: "x"}))
    with pytest.raises(InputError, match=name):
        GridSDF(GridFieldConfig(**{name: 16.5}))


@pytest.mark.parametrize("bad", [5, 27, True, 19.0, "19"])
def test_a_bad_hash_size_is_named(bad):
    with pytest.raises(InputError, match="hash_log2"):
        GridSDF(GridFieldConfig(hash_log2=bad))


def test_the_hash_reaches_the_field_through_grid_options():
    cfg = FieldConfig(kind="grid", grid_options={"max_res": 256, "hash_log2": 16})
    f = make_grid_field(cfg)
    assert f.hashed[-1] and f.table.shape[0] < 256**3
