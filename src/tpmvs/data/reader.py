"""Read a ``tpmvs-scene/1`` folder (SPEC §2), checking everything it loads.

:func:`read_scene` drives one :class:`~tpmvs.data.problems.Reporter`: strict for
``load_scene`` (first error raised), collecting for ``validate_scene``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from tpmvs._limits import check_memory
from tpmvs._safe_json import read_json
from tpmvs.data import files as F
from tpmvs.data import layout as L
from tpmvs.data.mosaic import check_mosaic_entry
from tpmvs.data.problems import Reporter
from tpmvs.data.types import FORMAT, GroundTruth, Modality, Scene
from tpmvs.errors import InputError, SceneError


def read_scene(root: Path, modalities: tuple[str, ...], rep: Reporter) -> Scene | None:
    """Read the modalities named in ``modalities`` (those present) and ``gt/``.

    A folder without ``scene.json`` but with MVAS's ``input_azimuth_maps/`` is
    read as MVAS data (see :mod:`tpmvs.data.mvas`).
    """
    root = Path(root)
    jpath = root / "scene.json"
    if not root.is_dir():
        rep.error(root, "is not a folder")
        return None
    if not jpath.is_file():
        from tpmvs.data import mvas

        if mvas.is_mvas_folder(root):
            return mvas.read_mvas(root, rep)
        rep.error(jpath, "is missing: not a tpmvs scene folder")
        return None
    try:
        meta = read_json(jpath)
    except SceneError as e:
        rep.error(e.path, e.fault)
        return None
    if meta.get("format") != FORMAT:
        rep.error(jpath, f"format is {meta.get('format')!r}, expected {FORMAT!r}")
    entries = meta.get("modalities")
    if not isinstance(entries, dict) or not entries:
        rep.error(jpath, "has no 'modalities' object naming at least one modality")
        return None
    for name in entries:
        if name not in L.MODALITIES:
            rep.warn(jpath, f"modality {name!r} is not one of {L.MODALITIES}; ignored")
    if "thermal" not in entries:
        rep.warn(jpath, "has no thermal modality")
    wanted = [n for n in modalities if n in entries and n in L.MODALITIES]
    if not wanted:
        rep.error(jpath, f"has none of the requested modalities {tuple(modalities)}")
        return None
    mods = {n: read_modality(root, n, entries[n], rep) for n in wanted}
    gt = read_gt(root, mods, rep)
    if rep.n_errors or any(m is None for m in mods.values()):
        return None
    return Scene(root, meta, mods.get("thermal"), mods.get("visible"), gt)


def _int_field(entry: dict[str, Any], key: str, where: str, jpath: Path, rep: Reporter) -> int:
    v = entry.get(key)
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        rep.error(jpath, f"{where}.{key} must be a positive integer, got {v!r}")
        return 0
    return v


def parse_angles(
    entry: dict[str, Any], where: str, jpath: Path, rep: Reporter
) -> np.ndarray | None:
    """``polarizer_angles_deg`` -> ``(A,)`` radians; at least 3 distinct mod π."""
    deg = entry.get("polarizer_angles_deg")
    try:
        a = np.asarray(deg, dtype=np.float64)
    except (TypeError, ValueError):
        a = np.zeros((0, 0))
    if a.ndim != 1 or not np.isfinite(a).all():
        rep.error(jpath, f"{where}.polarizer_angles_deg must be a list of numbers, got {deg!r}")
        return None
    from tpmvs.polarimetry import distinct_angles_mod_pi

    distinct = distinct_angles_mod_pi(np.deg2rad(a)) if a.size else 0
    if distinct < 3:
        rep.error(
            jpath,
            f"{where}.polarizer_angles_deg {deg} has {distinct} distinct angles mod 180°: "
            "the linear Stokes vector needs at least 3",
        )
        return None
    if len({L.angle_tag(x) for x in a}) != len(a):
        rep.error(jpath, f"{where}.polarizer_angles_deg {deg}: two angles share a file name")
        return None
    return np.deg2rad(a)


def read_modality(root: Path, name: str, entry: Any, rep: Reporter) -> Modality | None:
    """One ``<modality>/`` set, as its ``scene.json`` entry describes it."""
    jpath, d, where = root / "scene.json", root / name, f"modalities.{name}"
    if not isinstance(entry, dict):
        rep.error(jpath, f"{where} must be an object")
        return None
    kind = entry.get("kind", "polarizer_angles")
    if kind not in L.KINDS:
        rep.error(jpath, f"{where}.kind {kind!r} is not one of {L.KINDS}")
        return None
    w, h, n = (_int_field(entry, k, where, jpath, rep) for k in ("width", "height", "views"))
    if not (w and h and n):
        return None
    check_mosaic_entry(entry, w, h, where, jpath, rep)
    try:
        check_memory(jpath, modality_bytes(entry, n, h, w), f"reading {where} ({n} views {w}x{h})")
    except SceneError as e:
        rep.error(e.path, e.fault)
        return None
    if not d.is_dir():
        rep.error(d, "is missing (scene.json lists this modality)")
        return None
    cams, scale_mat = F.read_cameras(d / "cameras.npz", n, w, h, rep)
    _check_extra_views(d, n, rep)
    reader = {"polarizer_angles": _read_angles_kind, "stokes": _read_stokes_kind}
    got = reader.get(kind, _read_aolp_kind)(d, entry, (n, h, w), where, jpath, rep)
    if got is None or cams is None:
        return None
    masks, fields = got
    m = Modality(name, cams, scale_mat, masks, kind=kind, meta=dict(entry), **fields)
    if m.aolp is None and m.stokes is not None:
        from tpmvs.polarimetry import aolp

        m.aolp = np.asarray(aolp(m.stokes), dtype=np.float32)
    if m.stokes is not None:
        _warn_unphysical(d, m.stokes, m.masks, rep)
    return m


def modality_bytes(entry: dict[str, Any], n: int, h: int, w: int) -> int:
    """Bytes a modality of ``n`` views ``h`` x ``w`` holds once read and on its way
    to a reconstruction: ``4·A`` (float32 images at ``A`` angles) + 12 (Stokes)
    + 4 (AoLP) + 1 (mask) + 24 (float64 Stokes while solving) + 32 (the
    trainer's per-pixel tensors) bytes per pixel."""
    angles = entry.get("polarizer_angles_deg")
    n_angles = len(angles) if isinstance(angles, list) else 4
    return n * h * w * (4 * n_angles + 73)


def _check_extra_views(d: Path, n: int, rep: Reporter) -> None:
    """Files of views beyond ``views``: scene.json and the folder disagree."""
    for sub in ("images", "masks", "stokes", "aolp"):
        for p in sorted((d / sub).glob("*")) if (d / sub).is_dir() else ():
            head = p.stem.split("_")[0]
            if head.isdigit() and int(head) >= n:
                rep.error(p, f"is a file of view {int(head)}, beyond the views = {n} of scene.json")
                return


def _warn_unphysical(d: Path, stokes: np.ndarray, masks: np.ndarray, rep: Reporter) -> None:
    s = stokes[masks].astype(np.float64)
    if len(s) == 0:
        return
    bad = (s[:, 0] <= 0) | (np.hypot(s[:, 1], s[:, 2]) > 1.001 * s[:, 0])
    if bad.mean() > 0.01:
        rep.warn(d, f"{100 * bad.mean():.1f}% of the object's pixels have s0 <= 0 or DoLP > 1")


# what a kind reader returns: the masks and the Modality fields it fills
_Read = tuple[np.ndarray, dict[str, np.ndarray]]


def _views(n: int, what: str) -> tqdm:
    return tqdm(range(n), desc=f"reading {what}", unit="view", leave=False, disable=None)


def _read_masks(d: Path, n: int, h: int, w: int, rep: Reporter) -> np.ndarray | None:
    masks = [F.read_mask(L.mask_path(d, i), w, h, rep) for i in range(n)]
    return None if any(m is None for m in masks) else np.stack(masks)


def _read_angles_kind(
    d: Path,
    entry: dict[str, Any],
    nhw: tuple[int, int, int],
    where: str,
    jpath: Path,
    rep: Reporter,
) -> _Read | None:
    n, h, w = nhw
    angles = parse_angles(entry, where, jpath, rep)
    try:
        enc = L.parse_encoding(d.name, entry.get("encoding"), f"{where}.encoding")
    except InputError as e:
        rep.error(jpath, str(e))
        return None
    masks = _read_masks(d, n, h, w, rep)
    if angles is None:
        return None
    images = np.empty((n, h, w, len(angles)), np.float32)
    ok = True
    for i in _views(n, f"{d.name} images"):
        for k, a in enumerate(np.rad2deg(angles)):
            img = F.read_image(L.image_path(d, i, a, enc.file), enc, w, h, rep)
            ok = ok and img is not None
            if img is not None:
                images[i, ..., k] = img
    if not ok or masks is None:
        return None
    from tpmvs.polarimetry import stokes_from_polarizer_images

    try:
        stokes = stokes_from_polarizer_images(
            images, angles, extinction_ratio=entry.get("polarizer_extinction_ratio")
        )
    except InputError as e:
        rep.error(jpath, f"{where}: {e}")
        return None
    stokes = np.asarray(stokes, dtype=np.float32)
    return masks, {"images": images, "angles_rad": angles, "stokes": stokes}


def _read_stokes_kind(
    d: Path,
    entry: dict[str, Any],
    nhw: tuple[int, int, int],
    where: str,
    jpath: Path,
    rep: Reporter,
) -> _Read | None:
    n, h, w = nhw
    masks = _read_masks(d, n, h, w, rep)
    views = []
    for i in _views(n, f"{d.name} Stokes"):
        p = L.stokes_path(d, i, "npy")
        if not p.is_file() and L.stokes_path(d, i, "tiff").is_file():
            p = L.stokes_path(d, i, "tiff")
        views.append(F.read_stokes(p, w, h, rep))
    if masks is None or any(s is None for s in views):
        return None
    return masks, {"stokes": np.stack(views)}


def _read_aolp_kind(
    d: Path,
    entry: dict[str, Any],
    nhw: tuple[int, int, int],
    where: str,
    jpath: Path,
    rep: Reporter,
) -> _Read | None:
    n, h, w = nhw
    aolps, masks = [], []
    for i in _views(n, f"{d.name} AoLP"):
        aolp, alpha = F.read_aolp_png(L.aolp_path(d, i), w, h, rep)
        mp = L.mask_path(d, i)
        if mp.is_file() or alpha is None:
            mask = F.read_mask(mp, w, h, rep)
        elif not alpha.any():
            rep.error(L.aolp_path(d, i), "has an empty alpha mask: no pixel on the object")
            mask = None
        else:
            mask = alpha
        aolps.append(aolp)
        masks.append(mask)
    if any(a is None for a in aolps) or any(m is None for m in masks):
        return None
    return np.stack(masks), {"aolp": np.stack(aolps)}


def read_gt(root: Path, mods: dict[str, Modality | None], rep: Reporter) -> GroundTruth:
    """``gt/mesh.ply`` and ``gt/<modality>_normals/`` where present."""
    gt = GroundTruth()
    mesh = root / "gt" / "mesh.ply"
    n_vertices = None
    if mesh.exists():
        from tpmvs.data.meshes import read_mesh

        try:
            n_vertices = len(read_mesh(mesh, process=False).vertices)
            gt.mesh_path = mesh
        except SceneError as e:
            rep.error(e.path, e.fault)
    for attr, fname in L.GT_VERTEX_FILES.items():
        p = root / "gt" / fname
        if p.exists():
            setattr(gt, attr, _read_vertex_values(p, n_vertices, rep))
    for name, m in mods.items():
        folder = root / "gt" / f"{name}_normals"
        if m is None or not folder.is_dir():
            continue
        normals = [
            F.read_normals(L.normals_path(root, name, i), m.width, m.height, rep)
            for i in range(m.n_views)
        ]
        if all(x is not None for x in normals):
            setattr(gt, f"{name}_normals", np.stack(normals))
    return gt


def _read_vertex_values(p: Path, n_vertices: int | None, rep: Reporter) -> np.ndarray | None:
    """``gt/vertex_*.npy``: ``(V,)`` finite values, one per vertex of ``gt/mesh.ply``."""
    if n_vertices is None:
        rep.error(p, "needs gt/mesh.ply (one value per vertex of it), which is missing or bad")
        return None
    try:
        a = np.load(p, allow_pickle=False)
    except Exception as e:  # any decoder failure is a fault of the file
        rep.error(p, f"cannot be read ({type(e).__name__}: {e})")
        return None
    if a.shape != (n_vertices,) or a.dtype.kind not in "fc":
        rep.error(
            p, f"must hold ({n_vertices},) numbers (one per mesh vertex), got {a.shape} {a.dtype}"
        )
        return None
    if not np.isfinite(a).all():
        rep.error(p, "has non-finite values")
        return None
    return a.astype(np.complex128 if a.dtype.kind == "c" else np.float64, copy=False)
