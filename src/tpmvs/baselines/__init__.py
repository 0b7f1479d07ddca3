"""The paper's baselines, built from the same field, tracer and trainer.

Importing this package registers them in :data:`tpmvs.recon.methods.METHODS`:
``mvas`` (visible AoLP, π/2-ambiguous TSC) and ``idr`` (thermal s0, IDR's
rendering network and photometric loss).
"""

from tpmvs.baselines.idr import IDRMethod, RenderingNetwork, normalise_intensity, photometric_l1
from tpmvs.baselines.mvas import MVASMethod, ambiguous_tsc_loss
from tpmvs.recon.methods import register_method

register_method("mvas", MVASMethod)
register_method("idr", IDRMethod)

__all__ = [
    "IDRMethod",
    "MVASMethod",
    "RenderingNetwork",
    "ambiguous_tsc_loss",
    "normalise_intensity",
    "photometric_l1",
]
