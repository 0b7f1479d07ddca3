"""Why the `paper` preset's Eikonal term jumps after its first Adam step.

Adam's first update moves every parameter by about ``lr`` whatever its gradient's
size. The paper's MLP starts with the weights on its positional-encoding channels
at exactly zero (geometric initialisation); one step sets them to ±lr, and the
channel ``sin(2^k x)`` multiplies them by ``2^k`` (up to 512 with 10 frequencies)
in ``∇f``. This script takes one Adam step on the SPEC §4 network (no data: a
silhouette-like loss on random points) and prints the mean ``‖∇f‖`` on the
initial sphere before and after, at several learning rates and frequency counts,
and with the encoding's columns (first layer and skip layer) held at zero.

    python benchmarks/bench_paper_spike.py
"""

from __future__ import annotations

import argparse
import sys

import torch

from tpmvs.fields import FieldConfig, make_field


def grad_norm_after_one_step(lr: float, n_freqs: int, width: int, freeze_pe: bool) -> tuple:
    torch.manual_seed(0)
    field = make_field(FieldConfig(width=width, n_freqs=n_freqs))
    x = torch.nn.functional.normalize(torch.randn(4096, 3), dim=1) * field_radius()
    g0 = field.sdf_and_gradient(x, create_graph=False)[1].norm(dim=1).mean().item()
    opt = torch.optim.Adam(field.parameters(), lr=lr)
    pts = torch.rand(4096, 3) * 2 - 1
    loss = torch.nn.functional.softplus(-50 * field.sdf(pts)).mean()  # any data term will do
    loss.backward()
    frozen = []  # (weight-norm direction v, its encoding columns)
    if freeze_pe:  # the encoding's columns start at zero in layer 0 and at the skip
        frozen.append((field.layers[0].parametrizations.weight.original1, slice(3, None)))
        for i in field.skip_in:
            enc = slice(-(field.d_in - 3), None)
            frozen.append((field.layers[i].parametrizations.weight.original1, enc))
        for v, cols in frozen:
            v.grad[:, cols] = 0.0
    opt.step()
    with torch.no_grad():
        for v, cols in frozen:
            v[:, cols] = 0.0  # Adam with a zero gradient leaves them at 0; be explicit
    g1 = field.sdf_and_gradient(x, create_graph=False)[1].norm(dim=1)
    eik = ((g1 - 1) ** 2).mean().item()
    return g0, g1.mean().item(), eik


def field_radius() -> float:
    return FieldConfig().init_radius


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--width", type=int, default=512)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    print("| lr | PE freqs | encoding columns | mean ‖∇f‖ before | after 1 step | Eikonal after |")
    print("| --- | --- | --- | --- | --- | --- |")
    for lr, nf, freeze in [
        (1e-3, 10, False), (1e-4, 10, False), (1e-3, 6, False),
        (1e-3, 10, True), (1e-4, 6, False),
    ]:  # fmt: skip
        g0, g1, eik = grad_norm_after_one_step(lr, nf, args.width, freeze)
        cols = "held at 0" if freeze else "trained"
        print(f"| {lr:g} | {nf} | {cols} | {g0:.3f} | {g1:.2f} | {eik:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
