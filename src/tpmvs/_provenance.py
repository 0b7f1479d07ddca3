"""What a run needs to be reproduced: versions, platform, device, seed, threads.

``environment()`` is recorded in ``OUT/config.json`` under ``"environment"``,
so a run folder says which tpmvs, torch and NumPy produced it, on which
Python, operating system and device, with which seed and CPU threads.
"""

from __future__ import annotations

import os
import platform
import sys
from typing import Any


def environment(device: Any = None, seed: int | None = None) -> dict[str, Any]:
    """Versions and machine facts of this process (JSON-able).

    Args:
        device: the torch device the run uses (its CUDA name is added).
        seed: the run's seed.
    """
    import numpy as np
    import torch

    from tpmvs import __version__

    env: dict[str, Any] = {
        "tpmvs": __version__,
        "torch": torch.__version__,
        "numpy": np.__version__,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "machine": platform.machine(),
        "device": None if device is None else str(device),
        "seed": seed,
        "torch_threads": torch.get_num_threads(),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "cuda": torch.version.cuda,
        "deterministic_algorithms": torch.are_deterministic_algorithms_enabled(),
    }
    if device is not None and str(device).startswith("cuda") and torch.cuda.is_available():
        env["device_name"] = torch.cuda.get_device_name(torch.device(device))
    return env


__all__ = ["environment"]
