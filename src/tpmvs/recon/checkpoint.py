"""Atomic checkpoints of a training run and the in-memory NaN-guard snapshot.

A checkpoint holds tensors and plain Python values only (dict, list, tuple, str,
int, float, bool, None): :func:`save_checkpoint` refuses anything else, and
:func:`load_checkpoint` reads with ``torch.load(weights_only=True)``, whose
restricted unpickler builds no other object and so runs no code from the file.
A run folder received from someone else is therefore safe to ``--resume``.
"""

from __future__ import annotations

import copy
import io
import pickle
import re
from pathlib import Path
from typing import Any

import torch

from tpmvs._atomic import atomic_write_bytes
from tpmvs.errors import SceneError

__all__ = ["Snapshot", "atomic_write_bytes", "load_checkpoint", "save_checkpoint"]


_PLAIN = (str, int, float, bool, type(None), torch.dtype, torch.device)


def check_plain(value: Any, where: str = "state") -> None:
    """Raise :class:`TypeError` naming the first entry of ``value`` that is not
    a tensor or a plain type (what ``torch.load(weights_only=True)`` accepts)."""
    stack = [(where, value)]
    while stack:
        name, v = stack.pop()
        if isinstance(v, dict):
            for k, x in v.items():
                if not isinstance(k, (str, int)):
                    raise TypeError(f"{name} has a key of type {type(k).__name__}")
                stack.append((f"{name}[{k!r}]", x))
        elif isinstance(v, (list, tuple)):
            stack.extend((f"{name}[{i}]", x) for i, x in enumerate(v))
        elif not isinstance(v, (torch.Tensor, *_PLAIN)):
            raise TypeError(
                f"{name} is a {type(v).__module__}.{type(v).__name__}; a checkpoint holds "
                "tensors and plain types only (convert it, e.g. torch.as_tensor or .tolist())"
            )


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """``torch.save`` ``state`` atomically (a crash never leaves half a file).

    Raises:
        TypeError: if ``state`` holds anything but tensors and plain types
            (a programming error: it could not be loaded back safely).
    """
    check_plain(state)
    buf = io.BytesIO()
    torch.save(state, buf)
    atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path: Path, device: torch.device) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`, safely.

    Only tensors and plain types are unpickled (``weights_only=True``); a file
    that asks for any other object (a class, a function such as ``os.system``)
    is refused before that object is built.

    Raises:
        SceneError: if the file is missing, unreadable, not a mapping, or needs
            more than tensors and plain types.
    """
    path = Path(path)
    if not path.is_file():
        raise SceneError(path, "no checkpoint to resume from")
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except pickle.UnpicklingError as e:
        raise SceneError(
            path,
            "refused: the checkpoint needs objects other than tensors and plain types "
            f"({_first_line(e)}); tpmvs never unpickles those (they could run code)",
        ) from None
    except Exception as e:  # a truncated or foreign file
        raise SceneError(
            path, f"unreadable checkpoint ({type(e).__name__}: {_first_line(e)})"
        ) from None
    if not isinstance(state, dict):
        raise SceneError(path, f"not a tpmvs checkpoint (holds a {type(state).__name__})")
    return state


def _first_line(e: BaseException) -> str:
    """The informative part of torch's multi-line message: the object a restricted
    load refused (``GLOBAL io.open``), else the first sentence."""
    text = " ".join(str(e).split())
    m = re.search(r"GLOBAL ([\w.]+)", text)
    if m:
        return f"it asks for {m.group(1)}"
    return (text.split(". ")[0] or type(e).__name__)[:200]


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
