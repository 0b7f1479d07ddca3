"""In-memory scene types shared by the reader, the writer, the simulator and the
trainer. No file I/O here (that lives in ``tpmvs.data.io``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tpmvs.geometry import Camera

FORMAT = "tpmvs-scene/1"


@dataclass
class Modality:
    """One self-contained multi-view set (``thermal/`` or ``visible/``).

    What a loaded modality holds depends on its input ``kind``:

    ============================  ==========  ==========  ======  ======
    kind                          images      angles_rad  stokes  aolp
    ============================  ==========  ==========  ======  ======
    ``"polarizer_angles"``        yes         yes         yes     yes
    ``"stokes"``                  None        None        yes     yes
    ``"aolp_png"`` (MVAS maps)    None        None        None    yes
    ============================  ==========  ==========  ======  ======

    ``cameras``, ``scale_mat`` and ``masks`` are always filled. The writer needs
    only the fields of the first columns marked for its kind (``images`` and
    ``angles_rad``; ``stokes``; ``aolp``) plus those three.

    Attributes:
        name: ``"thermal"`` or ``"visible"``.
        cameras: one :class:`~tpmvs.geometry.Camera` per view, all of one size.
        scale_mat: ``(4, 4)`` IDR normalisation, ``x_world = scale_mat @ x_norm``.
        masks: ``(N, H, W)`` bool, True on the object.
        stokes: ``(N, H, W, 3)`` float32 linear Stokes ``(s0, s1, s2)`` in the image
            frame of SPEC §1, in the modality's image units (None for
            ``"aolp_png"``, where only the angle is known).
        images: ``(N, H, W, A)`` float32 intensities behind an ideal polarizer at
            ``angles_rad`` (channels-last), or None for Stokes/AoLP inputs.
        angles_rad: ``(A,)`` polarizer angles, radians, or None.
        aolp: ``(N, H, W)`` float32 AoLP in [0, π) (derived from ``stokes`` or read
            from MVAS-style maps).
        kind: input kind of ``scene.json``: ``"polarizer_angles"``, ``"stokes"`` or
            ``"aolp_png"``.
        meta: the modality's entry of ``scene.json`` (units, ``encoding`` of the
            images, ``polarizer_extinction_ratio``, ...; see docs/scene-format.md).
    """

    name: str
    cameras: list[Camera]
    scale_mat: np.ndarray
    masks: np.ndarray
    stokes: np.ndarray | None = None
    images: np.ndarray | None = None
    angles_rad: np.ndarray | None = None
    aolp: np.ndarray | None = None
    kind: str = "polarizer_angles"
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n_views(self) -> int:
        return len(self.cameras)

    @property
    def width(self) -> int:
        return self.cameras[0].width

    @property
    def height(self) -> int:
        return self.cameras[0].height

    @property
    def K(self) -> np.ndarray:
        """``(N, 3, 3)``"""
        return np.stack([c.K for c in self.cameras])

    @property
    def R(self) -> np.ndarray:
        """``(N, 3, 3)``"""
        return np.stack([c.R for c in self.cameras])

    @property
    def t(self) -> np.ndarray:
        """``(N, 3)``"""
        return np.stack([c.t for c in self.cameras])


@dataclass
class GroundTruth:
    """Optional ``gt/`` contents.

    Attributes:
        mesh_path: ``gt/mesh.ply`` (world units) or None.
        thermal_normals: ``(N, H, W, 3)`` float32 world-frame unit normals, NaN off
            the object, or None.
        visible_normals: the same for the visible views (``gt/visible_normals/``).
        vertex_temperature_K: ``(V,)`` float64 surface temperature, kelvin, at each
            vertex of ``gt/mesh.ply`` (``gt/vertex_temperature_K.npy``), or None.
        vertex_eta: ``(V,)`` refractive index at each vertex of ``gt/mesh.ply``, float64
            or complex128 ``n + iκ`` where a part is a metal (``gt/vertex_eta.npy``), or None.
    """

    mesh_path: Path | None = None
    thermal_normals: np.ndarray | None = None
    visible_normals: np.ndarray | None = None
    vertex_temperature_K: np.ndarray | None = None
    vertex_eta: np.ndarray | None = None


@dataclass
class Scene:
    """A loaded ``tpmvs-scene/1`` folder.

    Attributes:
        root: the scene folder.
        meta: the whole of ``scene.json``.
        thermal: the thermal set; None only for a visible-only scene (e.g. an MVAS
            data folder loaded as is).
        visible: the optional visible set.
        gt: ground truth, where the folder has it.
    """

    root: Path
    meta: dict[str, Any]
    thermal: Modality | None
    visible: Modality | None = None
    gt: GroundTruth = field(default_factory=GroundTruth)

    def modality(self, name: str) -> Modality:
        m = getattr(self, name, None) if name in ("thermal", "visible") else None
        if m is None:
            from tpmvs.errors import SceneError

            raise SceneError(self.root, f"scene has no {name!r} modality")
        return m
