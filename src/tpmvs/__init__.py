"""tpmvs: thermal polarimetric multi-view stereo.

Layers (each imports only the ones above it in this list):

``physics`` -> ``polarimetry`` -> ``geometry`` -> ``data`` -> ``simulate`` ->
``fields`` -> ``render`` -> ``recon`` -> ``baselines`` -> ``evaluate`` -> ``cli``.

Importing ``tpmvs`` is cheap: subpackages are imported on first use.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_SUBPACKAGES = (
    "physics",
    "polarimetry",
    "geometry",
    "data",
    "simulate",
    "fields",
    "render",
    "recon",
    "baselines",
    "evaluate",
    "capture",
    "cli",
)


def __getattr__(name: str) -> Any:
    if name in _SUBPACKAGES:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module 'tpmvs' has no attribute {name!r}")


__all__ = ["__version__", *_SUBPACKAGES]
