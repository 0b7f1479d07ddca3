"""Scene folder I/O, the one place that reads and writes images and poses.

* :func:`load_scene` reads a ``tpmvs-scene/1`` folder (or an MVAS data folder),
  checks it and raises :class:`~tpmvs.errors.SceneError` at the first fault;
* :func:`write_scene` writes one atomically;
* :func:`validate_scene` lists every fault and never raises.

The folder layout is described in ``docs/scene-format.md``.
"""

from __future__ import annotations

from pathlib import Path

from tpmvs.data.problems import Problem, Reporter
from tpmvs.data.reader import read_scene
from tpmvs.data.types import Scene
from tpmvs.data.writer import write_scene

__all__ = ["Problem", "load_scene", "validate_scene", "write_scene"]


def load_scene(path: str | Path, modalities: tuple[str, ...] = ("thermal", "visible")) -> Scene:
    """Load a scene folder, checking every file it reads (SPEC §2).

    Args:
        path: the scene folder (with ``scene.json``), or an MVAS data folder.
        modalities: which modalities to load, among those the folder has.

    Returns:
        The :class:`~tpmvs.data.types.Scene`. Per modality: ``cameras``,
        ``scale_mat``, ``masks`` and ``aolp`` always; ``stokes`` unless the input
        kind is ``"aolp_png"``; ``images``/``angles_rad`` for polarizer images.

    Raises:
        SceneError: naming the first faulty file and its fault.
    """
    scene = read_scene(Path(path), tuple(modalities), Reporter(strict=True))
    assert scene is not None  # a strict reporter raises before returning None
    return scene


def validate_scene(path: str | Path) -> list[Problem]:
    """Every problem of a scene folder, errors and warnings; never raises.

    Checks everything :func:`load_scene` checks, for all modalities: ``scene.json``
    and its format, view count and image size, cameras that decompose, one
    invertible ``scale_mat``, polarizer angles that determine the linear Stokes
    vector, missing, wrong-size or non-finite images, empty masks, ground truth.

    Returns:
        The problems found, in reading order (empty for a clean scene).
    """
    rep = Reporter(strict=False)
    try:
        read_scene(Path(path), ("thermal", "visible"), rep)
    except Exception as e:  # a fault no check anticipated is still a fault of the scene
        rep.error(path, f"could not be read ({type(e).__name__}: {e})")
    return rep.problems
