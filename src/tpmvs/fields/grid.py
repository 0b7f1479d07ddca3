"""A CPU-fast SDF: multiresolution dense feature grids + a tiny MLP + a sphere base.

``sdf(x) = base(x) + MLP([x, grid features(x)])``. The base is the sphere
``|x| - r0`` or (``init="hull"``) a fixed grid of the silhouettes' visual hull
(:mod:`tpmvs.recon.hull`, set by the trainer); the last MLP layer starts at zero,
so at initialisation the field *is* its base (geometric initialisation without
the IDR weight recipe), and training learns the residual. Grid features are gathered by
trilinear interpolation written with ``index_select`` (not ``grid_sample``) so
that the Eikonal term can back-propagate through ``∇sdf`` (double backward).

Coordinates are normalised (inside the unit sphere); the grids cover
``[-bound, bound]³`` and clamp outside it, where the sphere base keeps the SDF
sensible. Levels are enabled coarse-to-fine by :meth:`GridSDF.set_step`.

A level finer than ``2**hash_log2`` vertices (``GridFieldConfig.hash_log2``) keeps
its features in a table of that many rows, addressed by a spatial hash of the
vertex (the XOR of its coordinates, y and z multiplied by large primes, as in
Instant-NGP's multiresolution hash encoding). Colliding vertices share a row; the coarser,
collision-free levels and the MLP tell them apart, and the surface, where the
gradients are, is a small part of the cube. A last level at 256³ or 512³ then costs the
memory and optimiser time of a dense level of ``2**hash_log2`` vertices.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from tpmvs.errors import InputError
from tpmvs.fields.base import SDFField

_CORNERS = torch.tensor(
    [[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=torch.long
)  # (8, 3)


@dataclass
class GridFieldConfig:
    """Options of :class:`GridSDF` (all lengths in normalised units)."""

    n_levels: int = 5
    """number of grid levels, resolutions geometric from ``base_res`` to ``max_res``."""
    base_res: int = 16
    """vertices per axis of the coarsest level."""
    max_res: int = 128
    """vertices per axis of the finest level."""
    n_features: int = 2
    """features stored per vertex and level."""
    hash_log2: int = 0
    """0: every level is a dense array. Otherwise a level with more than
    ``2**hash_log2`` vertices is stored in a spatially hashed table of ``2**hash_log2``
    rows (12–26), which bounds memory and optimiser time whatever ``max_res``."""
    hidden: int = 64
    """width of the MLP's hidden layers."""
    n_hidden_layers: int = 1
    """number of hidden layers of the MLP."""
    feature_dim: int = 0
    """extra outputs besides the SDF (for rendering networks)."""
    init_radius: float = 0.5
    """radius of the sphere the field starts as."""
    bound: float = 1.0
    """half-size of the cube the grids cover."""
    gradient: str = "analytic"
    """``"analytic"`` (forward-mode, cheapest), ``"autograd"`` or ``"fd"`` (central
    finite differences of step ``fd_step``)."""
    fd_step: float = 2e-3
    """finite-difference step, normalised units (a fraction of the finest cell)."""
    c2f_start: int = 2
    """levels active at step 0 (coarse-to-fine)."""
    c2f_every: int = 0
    """enable one more level every this many steps (0: all levels from the start)."""
    init: str = "sphere"
    """what the field starts as: ``"sphere"`` (radius ``init_radius``) or ``"hull"``
    (the masks' visual hull, a fixed base grid the trainer fills; the object's thin
    and protruding parts are there from the first step). Measured worse than the
    sphere on spot, the bottle and the spindle (``benchmarks/results/suite.md``):
    the hull is loose where no silhouette touches the surface, and detached TSC
    carves that slowly."""
    init_res: int = 128
    """``init="hull"``: vertices per axis of the base grid."""
    hull_margin_px: float = 1.0
    """``init="hull"``: silhouettes are grown by this many pixels before the hull is
    taken, so that parts thinner than the base grid's cells survive."""


class GridSDF(SDFField):
    """Signed distance field on multiresolution dense grids (see module docstring).

    Args:
        cfg: a :class:`GridFieldConfig`.
    """

    def __init__(self, cfg: GridFieldConfig | None = None) -> None:
        super().__init__()
        cfg = cfg or GridFieldConfig()
        _check_config(cfg)
        self.cfg = cfg
        self.feature_dim = cfg.feature_dim
        self.resolutions = level_resolutions(cfg)
        sizes = table_sizes(cfg, self.resolutions)
        self.hashed = [size < r**3 for size, r in zip(sizes, self.resolutions, strict=True)]
        offsets = torch.tensor([0, *sizes[:-1]]).cumsum(0)
        self.register_buffer("offsets", offsets, persistent=False)
        self.register_buffer("res_tensor", torch.tensor(self.resolutions), persistent=False)
        self.register_buffer("hash_tensor", torch.tensor(self.hashed), persistent=False)
        self.register_buffer("size_tensor", torch.tensor(sizes), persistent=False)
        self.table = nn.Parameter(torch.empty(sum(sizes), cfg.n_features).uniform_(-1e-4, 1e-4))
        layers: list[nn.Module] = []
        width = 3 + cfg.n_levels * cfg.n_features
        for _ in range(cfg.n_hidden_layers):
            layers += [nn.Linear(width, cfg.hidden), nn.Softplus(beta=100)]
            width = cfg.hidden
        last = nn.Linear(width, 1 + cfg.feature_dim)
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)
        self.mlp = nn.Sequential(*layers, last)
        self.register_buffer("level_mask", torch.ones(cfg.n_levels), persistent=False)
        if cfg.init == "hull":  # filled by set_base (trainer) or a checkpoint
            self.register_buffer("base_grid", torch.zeros(cfg.init_res**3))
        self.set_step(0)

    @property
    def needs_base(self) -> bool:
        """True while an ``init="hull"`` field has no base grid yet."""
        return self.cfg.init == "hull" and not bool(self.base_grid.any())

    def set_base(self, values: torch.Tensor) -> None:
        """Set the fixed base grid (``(init_res³,)``, x fastest, normalised units)."""
        n = self.cfg.init_res**3
        if self.cfg.init != "hull" or values.numel() != n:
            raise InputError("base", f"need {n} values for an init='hull' field")
        self.base_grid.copy_(values.reshape(-1).to(self.base_grid))

    def base(self, x: torch.Tensor, with_grad: bool = False):
        """The base SDF ``(N,)`` at ``x`` (and its gradient ``(N, 3)``)."""
        if self.cfg.init != "hull":
            r = x.norm(dim=-1)
            s = r - self.cfg.init_radius
            return (s, x / r.clamp_min(1e-12)[:, None]) if with_grad else s
        b, res = self.cfg.bound, self.cfg.init_res
        xc = x.clamp(-b, b)
        out = (x - xc).norm(dim=-1)  # beyond the cube: add the distance to it
        u = ((xc + b) / (2 * b)).to(self.base_grid.dtype) * (res - 1)
        p0 = u.detach().floor().clamp(0, res - 2)
        f = u - p0
        corners = _CORNERS.to(x.device)
        idx = p0.long()[:, None, :] + corners  # (N, 8, 3)
        vals = self.base_grid[idx[..., 0] + res * (idx[..., 1] + res * idx[..., 2])]  # (N, 8)
        sel = corners.bool()
        fac = torch.where(sel, f[:, None, :], 1 - f[:, None, :])  # (N, 8, 3)
        s = (fac.prod(-1) * vals).sum(1) + out
        if not with_grad:
            return s
        sign = sel.to(u.dtype) * 2 - 1
        dw = torch.stack(
            [sign[:, d] * fac[..., (d + 1) % 3] * fac[..., (d + 2) % 3] for d in range(3)], dim=-1
        )  # (N, 8, 3)
        inside = ((x > -b) & (x < b)).to(u.dtype)
        g = torch.einsum("nc,ncd->nd", vals, dw) * (res - 1) / (2 * b) * inside
        g = g + (x - xc) / out.clamp_min(1e-12)[:, None] * (out > 0)[:, None]
        return s, g

    def set_step(self, step: int) -> None:
        """Coarse-to-fine: enable ``c2f_start + step // c2f_every`` levels."""
        cfg = self.cfg
        n = cfg.n_levels if cfg.c2f_every <= 0 else cfg.c2f_start + step // cfg.c2f_every
        n = max(1, min(cfg.n_levels, n))
        self.level_mask.zero_()
        self.level_mask[:n] = 1.0
        self.active_levels = n

    def encode(self, x: torch.Tensor, with_grad: bool = False):
        """Trilinearly interpolated features ``(N, n_levels * n_features)`` of ``x`` ``(N, 3)``.

        One gather for all active levels (so the backward pass fills the table's
        gradient once, not once per level). With ``with_grad`` also returns the
        analytic Jacobian ``(N, n_levels * n_features, 3)``.
        """
        b, n_f, n_act = self.cfg.bound, self.cfg.n_features, self.active_levels
        N = x.shape[0]
        u = ((x.clamp(-b, b) + b) / (2 * b)).to(self.table.dtype)  # (N, 3) in [0, 1]
        res = self.res_tensor[:n_act].to(u)  # (L,)
        p = u[:, None, :] * (res[:, None] - 1)  # (N, L, 3)
        p0 = p.detach().floor().clamp_min(0).minimum(res[:, None] - 2)
        f = p - p0  # fractional position, differentiable in x
        corners = _CORNERS.to(x.device)
        idx = p0.long()[:, :, None, :] + corners  # (N, L, 8, 3)
        flat = self._rows(idx, n_act) + self.offsets[:n_act, None]
        table = self.table.index_select(0, flat.reshape(-1)).view(N, n_act, 8, n_f)
        sel = corners.bool()
        fac = torch.where(sel, f[:, :, None, :], 1 - f[:, :, None, :])  # (N, L, 8, 3)
        w = fac.prod(-1)  # (N, L, 8)
        enc = (w[..., None] * table).sum(2).reshape(N, n_act * n_f)
        pad = self.cfg.n_levels - n_act
        if pad:
            enc = torch.cat([enc, enc.new_zeros(N, pad * n_f)], dim=1)
        if not with_grad:
            return enc
        sign = sel.to(u.dtype) * 2 - 1  # d fac / d f
        dw = torch.stack(
            [sign[:, d] * fac[..., (d + 1) % 3] * fac[..., (d + 2) % 3] for d in range(3)], dim=-1
        )  # (N, L, 8, 3): d w / d f_d, the product of the other two factors
        inside = ((x > -b) & (x < b)).to(u.dtype)  # clamping kills the gradient outside
        scale = (res - 1)[None, :, None] / (2 * b) * inside[:, None, :]  # (N, L, 3)
        jac = torch.einsum("nlcf,nlcd->nlfd", table, dw) * scale[:, :, None, :]
        jac = jac.reshape(N, n_act * n_f, 3)
        if pad:
            jac = torch.cat([jac, jac.new_zeros(N, pad * n_f, 3)], dim=1)
        return enc, jac

    def _rows(self, idx: torch.Tensor, n_act: int) -> torch.Tensor:
        """Rows ``(N, L, 8)`` within each level's table of the vertices ``idx``
        ``(N, L, 8, 3)``: x fastest on a dense level, the spatial hash on a hashed one."""
        r = self.res_tensor[:n_act, None]
        dense = idx[..., 0] + r * (idx[..., 1] + r * idx[..., 2])
        if not any(self.hashed[:n_act]):
            return dense
        h = spatial_hash(idx) & (self.size_tensor[:n_act, None] - 1)
        return torch.where(self.hash_tensor[:n_act, None], h, dense)

    def _analytic(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """SDF ``(N,)`` and gradient ``(N, 3)`` by forward-mode differentiation."""
        enc, denc = self.encode(x, with_grad=True)
        h = torch.cat([x, enc], dim=-1)
        eye = torch.eye(3, dtype=x.dtype, device=x.device).expand(len(x), 3, 3)
        jac = torch.cat([eye, denc], dim=1)  # (N, C, 3): d h / d x
        layers = list(self.mlp)
        for i, layer in enumerate(layers):
            if isinstance(layer, nn.Linear):
                last = i == len(layers) - 1
                w = layer.weight[:1] if last else layer.weight
                h = torch.nn.functional.linear(h, w, layer.bias[:1] if last else layer.bias)
                jac = torch.einsum("oc,ncd->nod", w, jac)
            else:  # Softplus(beta): derivative sigmoid(beta h), 1 where torch's is linear
                bh = layer.beta * h
                ds = torch.where(bh > layer.threshold, torch.ones_like(bh), torch.sigmoid(bh))
                jac = jac * ds[..., None]
                h = layer(h)
        if self.cfg.init != "hull":  # (h + r) - r0: the sphere's results, bit for bit
            r = x.norm(dim=-1, keepdim=True)
            return h[:, 0] + r[:, 0] - self.cfg.init_radius, jac[:, 0] + x / r.clamp_min(1e-12)
        base, dbase = self.base(x, with_grad=True)
        return h[:, 0] + base, jac[:, 0] + dbase

    def _raw(self, x: torch.Tensor) -> torch.Tensor:
        """``(N, 1 + feature_dim)``: SDF then features."""
        if x.ndim != 2 or x.shape[-1] != 3:
            raise InputError("x", f"expected points of shape (N, 3), got {tuple(x.shape)}")
        h = self.mlp(torch.cat([x, self.encode(x)], dim=-1))
        return torch.cat([h[:, :1] + self.base(x)[:, None], h[:, 1:]], dim=-1)

    def sdf(self, x: torch.Tensor) -> torch.Tensor:
        """Signed distance ``(N,)`` at normalised points ``x`` ``(N, 3)``."""
        return self._raw(x)[:, 0]

    def sdf_and_feature(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``((N,), (N, feature_dim))``."""
        out = self._raw(x)
        return out[:, 0], out[:, 1:]

    def sdf_and_gradient(
        self, x: torch.Tensor, create_graph: bool = True
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """SDF ``(N,)`` and its spatial gradient ``(N, 3)``.

        With ``cfg.gradient == "fd"`` the gradient is a central difference (six
        extra evaluations, differentiable in the parameters by construction).
        """
        if self.cfg.gradient == "analytic":
            s, g = self._analytic(x)
            if not create_graph:
                s, g = s.detach(), g.detach()
            return s, g
        if self.cfg.gradient == "fd":
            h = self.cfg.fd_step
            eye = torch.eye(3, dtype=x.dtype, device=x.device) * h
            pts = torch.cat([x[:, None, :] + eye, x[:, None, :] - eye], dim=1).reshape(-1, 3)
            s_all = self.sdf(torch.cat([x, pts], dim=0))
            s, pm = s_all[: len(x)], s_all[len(x) :].view(len(x), 2, 3)
            g = (pm[:, 0] - pm[:, 1]) / (2 * h)
            if not create_graph:
                s, g = s.detach(), g.detach()
            return s, g
        with torch.enable_grad():
            xg = x if x.requires_grad else x.detach().requires_grad_(True)
            s = self.sdf(xg)
            (g,) = torch.autograd.grad(s.sum(), xg, create_graph=create_graph)
        if not create_graph:
            s = s.detach()
        return s, g

    def tv_loss(self) -> torch.Tensor:
        """Mean squared difference of neighbouring grid features over active levels
        (a smoothness prior; scale-free across levels by multiplying with ``res``).
        Hashed levels have no neighbours in their table and are left out."""
        total = self.table.new_zeros(())
        for lvl, res in enumerate(self.resolutions[: self.active_levels]):
            if self.hashed[lvl]:
                continue
            start = int(self.offsets[lvl])
            g = self.table[start : start + res**3].view(res, res, res, -1)  # (z, y, x, F)
            for d in range(3):
                total = total + g.diff(dim=d).pow(2).mean() * res
        return total


def _check_config(cfg: GridFieldConfig) -> None:
    for name in ("n_levels", "base_res", "max_res", "n_features", "hidden", "n_hidden_layers"):
        v = getattr(cfg, name)
        if isinstance(v, bool) or not isinstance(v, int):
            raise InputError(name, f"must be an integer, got {v!r}")
    if cfg.n_levels < 1:
        raise InputError("n_levels", f"must be at least 1, got {cfg.n_levels}")
    if not 2 <= cfg.base_res <= cfg.max_res:
        raise InputError("base_res", f"need 2 <= base_res <= max_res, got {cfg.base_res}")
    if cfg.gradient not in ("analytic", "autograd", "fd"):
        raise InputError("gradient", f"must be analytic, autograd or fd, got {cfg.gradient!r}")
    if cfg.init not in ("sphere", "hull"):
        raise InputError("init", f"must be 'sphere' or 'hull', got {cfg.init!r}")
    if cfg.init == "hull" and not 2 <= cfg.init_res <= 512:
        raise InputError("init_res", f"need 2 <= init_res <= 512, got {cfg.init_res}")
    if isinstance(cfg.hash_log2, bool) or not isinstance(cfg.hash_log2, int):
        raise InputError("hash_log2", f"must be an integer, got {cfg.hash_log2!r}")
    if cfg.hash_log2 != 0 and not 12 <= cfg.hash_log2 <= 26:
        raise InputError("hash_log2", f"must be 0 (dense) or 12-26, got {cfg.hash_log2}")
    if cfg.max_res > 4096:  # the hash's products must stay exact in int64
        raise InputError("max_res", f"must be at most 4096, got {cfg.max_res}")
    rows = sum(table_sizes(cfg, level_resolutions(cfg)))
    if rows > MAX_ROWS:
        raise InputError(
            "max_res",
            f"{cfg.n_levels} levels up to {cfg.max_res}^3 need {rows / 1e6:.0f} M table rows "
            f"(at most {MAX_ROWS / 1e6:.0f} M); hash the fine levels, e.g. hash_log2=21",
        )


MAX_ROWS = 64 * 1024**2
"""Most rows all levels' tables may hold together (64 Mi: 512 MiB of float32 at two
features, before the optimiser's state)."""

_PRIMES = (1, 2654435761, 805459861)  # Instant-NGP's: x keeps its own bits


def level_resolutions(cfg: GridFieldConfig) -> list[int]:
    """Vertices per axis of each level: geometric from ``base_res`` to ``max_res``."""
    growth = (cfg.max_res / cfg.base_res) ** (1 / max(cfg.n_levels - 1, 1))
    return [round(cfg.base_res * growth**lvl) for lvl in range(cfg.n_levels)]


def table_sizes(cfg: GridFieldConfig, resolutions: list[int]) -> list[int]:
    """Rows of each level's table: ``res³``, or ``2**hash_log2`` where that is fewer."""
    if cfg.hash_log2 == 0:
        return [r**3 for r in resolutions]
    return [min(r**3, 2**cfg.hash_log2) for r in resolutions]


def spatial_hash(idx: torch.Tensor) -> torch.Tensor:
    """The hash of integer vertex coordinates ``idx`` ``(..., 3)`` (non-negative int64,
    before the table's mask): ``x·p0 XOR y·p1 XOR z·p2``. The products stay below
    2^44 for coordinates below 2^12, so int64 holds them exactly."""
    return (idx[..., 0] * _PRIMES[0]) ^ (idx[..., 1] * _PRIMES[1]) ^ (idx[..., 2] * _PRIMES[2])


def make_grid_field(cfg: object | None = None) -> GridSDF:
    """Build a :class:`GridSDF` from a :class:`tpmvs.fields.FieldConfig`.

    Options come from ``cfg.grid_options`` (a dict of :class:`GridFieldConfig`
    fields; unknown names are an error), ``init_radius`` and ``feature_dim`` from
    ``cfg`` itself. A :class:`GridFieldConfig` or a plain dict is accepted too.
    """
    return GridSDF(grid_config(cfg))


def grid_config(cfg: object | None = None) -> GridFieldConfig:
    """The :class:`GridFieldConfig` that :func:`make_grid_field` builds from ``cfg``
    (the same inputs), checked: an unknown or bad option is an :class:`InputError`."""
    if isinstance(cfg, GridFieldConfig):
        _check_config(cfg)
        return cfg
    names = GridFieldConfig.__dataclass_fields__
    if isinstance(cfg, dict):
        opts = dict(cfg)
    else:
        opts = {k: getattr(cfg, k) for k in ("init_radius", "feature_dim") if hasattr(cfg, k)}
        opts.update(getattr(cfg, "grid_options", None) or {})
    unknown = sorted(set(opts) - set(names))
    if unknown:
        raise InputError("grid_options", f"unknown option(s) {unknown}; known: {sorted(names)}")
    out = GridFieldConfig(**opts)
    _check_config(out)
    return out
