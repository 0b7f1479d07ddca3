"""Losses, presets, the trainer, checkpoints and mesh extraction.

``reconstruct(scene, out_dir, preset("small"))`` runs the paper's method.
"""

from tpmvs.recon.config import PRESETS, TrainConfig, preset
from tpmvs.recon.losses import eikonal_loss, projected_tangents, silhouette_loss, tsc_loss
from tpmvs.recon.mesh import extract_mesh
from tpmvs.recon.methods import METHODS, Method, make_method, register_method
from tpmvs.recon.trainer import ReconResult, reconstruct

__all__ = [
    "METHODS",
    "PRESETS",
    "Method",
    "ReconResult",
    "TrainConfig",
    "eikonal_loss",
    "extract_mesh",
    "make_method",
    "preset",
    "projected_tangents",
    "reconstruct",
    "register_method",
    "silhouette_loss",
    "tsc_loss",
]
