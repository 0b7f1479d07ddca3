"""The mean of a field's parameters over the last part of training (Polyak–Ruppert).

Each step of a stochastic optimiser moves the field by a random amount around where
the loss would take it: a new batch of pixels, a new sample of the fused points. The
mesh of the last step keeps that step's noise. The mean of the parameters over the
last steps keeps less of it, for no extra training (``TrainConfig.average_from``).

:class:`ParameterAverage` holds the running mean, or an exponential moving average
with ``decay`` > 0, of every floating-point entry of a module's ``state_dict`` from
step ``start`` on; other entries are the last step's.
"""

from __future__ import annotations

import torch
from torch import nn

from tpmvs.errors import InputError

__all__ = ["ParameterAverage", "check_average_options"]


def check_average_options(average_from, decay) -> None:
    """Raise :class:`InputError` unless ``average_from`` is None or a share in [0, 1)
    and ``decay`` is in [0, 1)."""

    def share(v) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v < 1

    if average_from is not None and not share(average_from):
        raise InputError(
            "average_from",
            f"must be null (off) or the share of the steps after which the field is "
            f"averaged, in [0, 1), got {average_from!r}",
        )
    if not share(decay):
        raise InputError(
            "average_decay",
            f"must be in [0, 1) (0: the plain mean; 0.99: a moving average over about "
            f"100 steps), got {decay!r}",
        )


class ParameterAverage:
    """Running mean (``decay == 0``) or moving average of a module's float state.

    Args:
        start: the first step (counted as steps done, 1 = after the first update)
            whose state is averaged.
        decay: 0 for the plain mean of every state from ``start`` on; in (0, 1) for
            ``avg ← decay · avg + (1 − decay) · state``, started at the state of step
            ``start``.
    """

    def __init__(self, start: int, decay: float = 0.0) -> None:
        self.start, self.decay = int(start), float(decay)
        self.n = 0
        self.values: dict[str, torch.Tensor] = {}

    @torch.no_grad()
    def update(self, module: nn.Module, step: int) -> None:
        """Take ``module``'s state after ``step`` steps into the average."""
        if step < self.start:
            return
        state = module.state_dict()
        self.n += 1
        for name, v in state.items():
            if self.n == 1 or name not in self.values or not v.is_floating_point():
                self.values[name] = v.detach().clone()
            elif self.decay > 0:
                self.values[name].lerp_(v, 1.0 - self.decay)
            else:
                self.values[name].add_(v - self.values[name], alpha=1.0 / self.n)

    def copy_to(self, module: nn.Module) -> bool:
        """Load the average into ``module``; False (and nothing done) if it is empty."""
        if self.n == 0:
            return False
        module.load_state_dict(self.values)
        return True

    def state(self) -> dict:
        return {"start": self.start, "decay": self.decay, "n": self.n, "values": self.values}

    def load(self, st: dict) -> None:
        """Continue a saved average; a run with other settings starts anew."""
        if int(st["start"]) != self.start or float(st["decay"]) != self.decay:
            self.n, self.values = 0, {}
            return
        self.n = int(st["n"])
        self.values = {k: v.clone() for k, v in st["values"].items()}
