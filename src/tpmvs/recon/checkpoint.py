"""Atomic checkpoints of a training run and the in-memory NaN-guard snapshot."""

from __future__ import annotations

import copy
import io
from pathlib import Path
from typing import Any

import torch

from tpmvs._atomic import atomic_write_bytes
from tpmvs.errors import SceneError

__all__ = ["Snapshot", "atomic_write_bytes", "load_checkpoint", "save_checkpoint"]


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """``torch.save`` ``state`` atomically (a crash never leaves half a file)."""
    buf = io.BytesIO()
    torch.save(state, buf)
    atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path: Path, device: torch.device) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Raises:
        SceneError: if the file is missing or unreadable.
    """
    path = Path(path)
    if not path.is_file():
        raise SceneError(path, "no checkpoint to resume from")
    try:
        return torch.load(path, map_location=device, weights_only=False)
    except Exception as e:  # a truncated or foreign file
        raise SceneError(path, f"unreadable checkpoint ({e})") from e


class Snapshot:
    """Last good in-memory copy of the trainable state (the NaN guard's roll-back)."""

    def __init__(self) -> None:
        self.state: dict[str, Any] | None = None

    def take(self, modules: dict[str, torch.nn.Module], optim: torch.optim.Optimizer) -> None:
        self.state = {
            "modules": {k: copy.deepcopy(m.state_dict()) for k, m in modules.items()},
            "optim": copy.deepcopy(optim.state_dict()),
        }

    def restore(self, modules: dict[str, torch.nn.Module], optim: torch.optim.Optimizer) -> bool:
        """Load the snapshot back; False if none was taken yet."""
        if self.state is None:
            return False
        for k, m in modules.items():
            m.load_state_dict(self.state["modules"][k])
        optim.load_state_dict(self.state["optim"])
        return True
