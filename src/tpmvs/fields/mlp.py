"""The SDF network of SPEC §4: an IDR-style MLP.

8 hidden layers (width configurable, 512 in the paper), Softplus(β=100),
positional encoding of 10 frequencies, the encoded input concatenated into the
4th layer, weight normalisation and the geometric initialisation of
Atzmon & Lipman (SAL) as used by IDR, which starts the field as the signed
distance of a sphere of radius ``init_radius``.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from tpmvs.errors import InputError
from tpmvs.fields.base import FieldConfig, SDFField
from tpmvs.fields.encoding import encoded_dim, positional_encoding


class MLPSDF(SDFField):
    """Softplus MLP SDF with positional encoding and an input skip.

    Args:
        cfg: :class:`FieldConfig` (``width``, ``depth``, ``skip_in``, ``n_freqs``,
            ``softplus_beta``, ``init_radius``, ``weight_norm``, ``feature_dim``).

    Output ``sdf`` is the first network output; the next ``feature_dim`` outputs
    are the feature vector.
    """

    def __init__(self, cfg: FieldConfig) -> None:
        super().__init__()
        if cfg.width < 8 or cfg.depth < 2:
            raise InputError("field", f"width >= 8 and depth >= 2 needed, got {cfg}")
        if any(not 0 < s < cfg.depth for s in cfg.skip_in):
            raise InputError("field.skip_in", f"layers must lie in 1..{cfg.depth - 1}")
        self.n_freqs = cfg.n_freqs
        self.feature_dim = cfg.feature_dim
        self.skip_in = tuple(cfg.skip_in)
        d_in = encoded_dim(3, cfg.n_freqs)
        self.d_in = d_in
        dims = [d_in] + [cfg.width] * cfg.depth + [1 + cfg.feature_dim]
        layers = []
        for layer in range(len(dims) - 1):
            out_dim = dims[layer + 1]
            if layer + 1 in self.skip_in:
                out_dim = dims[layer + 1] - d_in  # the skip concatenation restores the width
            lin = nn.Linear(dims[layer], out_dim)
            _geometric_init(lin, layer, len(dims) - 1, dims, cfg, d_in)
            layers.append(lin)
        self.layers = nn.ModuleList(layers)
        self.act = nn.Softplus(beta=cfg.softplus_beta)
        self._calibrate(cfg.init_radius)
        if cfg.weight_norm:
            for i, lin in enumerate(self.layers):
                self.layers[i] = nn.utils.parametrizations.weight_norm(lin)

    def _calibrate(self, radius: float) -> None:
        """Shift and scale the output so that the sphere of ``radius`` is the zero set
        and ``‖∇f‖ = 1`` there on average.

        The SAL/IDR initialisation is exact only for wide ReLU networks; narrow
        ones (CPU presets) drift by tenths of a unit without this correction.
        """
        gen = torch.Generator().manual_seed(0)
        x = torch.nn.functional.normalize(torch.randn(2048, 3, generator=gen), dim=1) * radius
        f, g = self.sdf_and_gradient(x, create_graph=False)
        m, gbar = float(f.mean()), float(g.norm(dim=1).mean())
        last = self.layers[-1]
        with torch.no_grad():
            last.weight[0] /= gbar
            last.bias[0] = (last.bias[0] - m) / gbar

    def sdf_and_feature(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """See :meth:`SDFField.sdf_and_feature`; ``x`` ``(N, 3)`` normalised."""
        enc = positional_encoding(x, self.n_freqs)
        h = enc
        last = len(self.layers) - 1
        for i, lin in enumerate(self.layers):
            if i in self.skip_in:
                h = torch.cat([h, enc], dim=1) / math.sqrt(2.0)
            h = lin(h)
            if i < last:
                h = self.act(h)
        return h[:, 0], h[:, 1:]


def _geometric_init(
    lin: nn.Linear, layer: int, n_layers: int, dims: list[int], cfg: FieldConfig, d_in: int
) -> None:
    """Initialise so that the untrained network is ≈ ‖x‖ − r (SAL/IDR scheme)."""
    out_dim = lin.weight.shape[0]
    with torch.no_grad():
        if layer == n_layers - 1:
            nn.init.normal_(lin.weight, mean=math.sqrt(math.pi) / math.sqrt(dims[layer]), std=1e-4)
            nn.init.constant_(lin.bias, -cfg.init_radius)
            return
        nn.init.constant_(lin.bias, 0.0)
        nn.init.normal_(lin.weight, 0.0, math.sqrt(2.0) / math.sqrt(out_dim))
        if cfg.n_freqs > 0 and layer == 0:
            lin.weight[:, 3:] = 0.0  # encoded frequencies start silent
        elif cfg.n_freqs > 0 and layer in cfg.skip_in:
            lin.weight[:, -(d_in - 3) :] = 0.0  # so does their copy at the skip
