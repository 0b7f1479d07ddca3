"""The scene folder (``tpmvs-scene/1``): in-memory types, reading, writing and
validation. The only layer that opens image and pose files."""

from tpmvs.data.io import Problem, load_scene, validate_scene, write_scene
from tpmvs.data.types import FORMAT, GroundTruth, Modality, Scene

__all__ = [
    "FORMAT",
    "GroundTruth",
    "Modality",
    "Problem",
    "Scene",
    "load_scene",
    "validate_scene",
    "write_scene",
]
