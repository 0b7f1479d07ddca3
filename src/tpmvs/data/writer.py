"""Write a :class:`~tpmvs.data.types.Scene` as a ``tpmvs-scene/1`` folder.

The folder is built in a hidden temporary sibling and renamed into place at the
end, so a crash or an interrupt never leaves a half-written scene behind.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import tifffile
from tqdm import tqdm

from tpmvs._atomic import make_parent, to_jsonable
from tpmvs.data import layout as L
from tpmvs.data.types import FORMAT, Modality, Scene
from tpmvs.errors import InputError, SceneError, WriteError


def write_scene(path: str | Path, scene: Scene, gt_mesh: Any = None) -> Path:
    """Write ``scene`` to the folder ``path`` (SPEC §2), atomically.

    Each modality is written in its ``kind``: ``"polarizer_angles"`` writes
    ``images`` at ``angles_rad`` with the ``encoding`` of ``meta`` (default:
    float32 TIFF for thermal, 16-bit PNG for visible; counts are rounded and
    clipped), ``"stokes"`` writes ``stokes`` as ``.npy``, ``"aolp_png"`` writes
    ``aolp`` as MVAS does (16-bit RGBA PNG, value = aolp·65535/π, alpha = mask).

    Args:
        path: the scene folder. An existing scene folder (or empty folder) there
            is replaced; any other existing path is refused.
        scene: what to write; ``scene.meta`` becomes ``scene.json`` (its
            ``modalities`` entry is rebuilt from the modalities).
        gt_mesh: ground-truth mesh in world units (a ``trimesh.Trimesh`` or a mesh
            file path), written as ``gt/mesh.ply``. None: ``scene.gt.mesh_path``
            is copied if set.

    Returns:
        The scene folder's path.

    Raises:
        InputError: if an array of ``scene`` has the wrong shape or values.
        SceneError: if ``path`` exists and is not a scene folder.
    """
    path = Path(path)
    check_replaceable(path)
    mods = [m for m in (scene.thermal, scene.visible) if m is not None]
    if not mods:
        raise InputError("scene", "has no modality to write")
    make_parent(path)
    tmp = _sibling_tempdir(path, "tmp")
    try:
        entries = {m.name: _write_modality(tmp, m) for m in mods}
        _write_gt(tmp, scene, gt_mesh)
        meta = {k: v for k, v in scene.meta.items() if k != "modalities"}
        meta = {"format": FORMAT, "units": meta.pop("units", "m"), **meta, "modalities": entries}
        meta["format"] = FORMAT
        (tmp / "scene.json").write_text(json.dumps(to_jsonable(meta), indent=2) + "\n")
        _swap_into_place(tmp, path)
    except WriteError:  # already names the file
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    except OSError as e:  # a full disk, a file-size limit: nothing appears at path
        shutil.rmtree(tmp, ignore_errors=True)
        raise WriteError(path, f"cannot be written ({_os_fault(e)}); left unchanged") from e
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def _os_fault(e: OSError) -> str:
    """``strerror`` of ``e`` with the file it concerns, if known."""
    what = e.strerror or str(e) or type(e).__name__
    if e.errno is None:  # NumPy's short write ("81920 requested and 932 written")
        what = f"{what}: the disk is full or a file-size limit was reached"
    return f"{what}: {Path(e.filename).name}" if e.filename else what


def _sibling_tempdir(path: Path, tag: str) -> Path:
    """A new hidden folder ``.<name>.<tag>-XXXX`` beside ``path`` (same file system,
    so the final rename is atomic)."""
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.{tag}-", dir=path.parent))
        tmp.chmod(0o777 & ~_umask())  # mkdtemp makes 0700; a scene gets the user's usual mode
        return tmp
    except OSError as e:
        raise SceneError(path, f"cannot be created ({e.strerror or e})") from e


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def staged_folder(path: str | Path) -> Iterator[Path]:
    """Build a folder that appears at ``path`` only when it is complete.

    Yields a path inside a hidden sibling folder; write everything there (e.g.
    :func:`write_scene` then extra files). When the block succeeds the staged
    folder replaces ``path`` (a previous scene there is removed); when it fails
    the staged folder is deleted and ``path`` is untouched.

    Raises:
        SceneError: if ``path`` exists and is not a scene folder (or empty folder).
    """
    path = Path(path)
    check_replaceable(path)
    make_parent(path)
    base = _sibling_tempdir(path, "stage")
    try:
        yield base / path.name
        _swap_into_place(base / path.name, path)
    except WriteError as e:  # from a writer inside: name the folder, not the staging one
        raise WriteError(path, e.fault) from e
    except OSError as e:
        raise WriteError(path, f"cannot be written ({_os_fault(e)}); left unchanged") from e
    finally:
        shutil.rmtree(base, ignore_errors=True)


def check_replaceable(path: str | Path) -> None:
    """Refuse to overwrite ``path`` unless it is absent, empty or a scene folder.

    Raises:
        SceneError: naming ``path`` if it exists and is anything else.
    """
    path = Path(path)
    if path.exists() and not _replaceable(path):
        raise SceneError(path, "exists and is not a tpmvs scene folder; refusing to replace it")


def _replaceable(path: Path) -> bool:
    return path.is_dir() and ((path / "scene.json").is_file() or not any(path.iterdir()))


def _swap_into_place(tmp: Path, path: Path) -> None:
    if not path.exists():
        os.replace(tmp, path)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{path.name}.old-", dir=path.parent))
    os.replace(path, old / "scene")
    os.replace(tmp, path)
    shutil.rmtree(old, ignore_errors=True)


def _check(name: str, a: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    if a is None:
        raise InputError(name, "is required for this kind but is None")
    a = np.asarray(a)
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        want = "(" + ", ".join("?" if s is None else str(s) for s in shape) + ")"
        raise InputError(name, f"expected shape {want}, got {a.shape}")
    return a


def _write_modality(root: Path, m: Modality) -> dict[str, Any]:
    name = f"scene.{m.name}"
    if m.name not in L.MODALITIES:
        raise InputError(f"{name}.name", f"must be one of {L.MODALITIES}")
    if m.kind not in L.KINDS:
        raise InputError(f"{name}.kind", f"must be one of {L.KINDS}, got {m.kind!r}")
    if not m.cameras:
        raise InputError(f"{name}.cameras", "is empty")
    n, w, h = m.n_views, m.width, m.height
    if any((c.width, c.height) != (w, h) for c in m.cameras):
        raise InputError(f"{name}.cameras", "do not all have the same image size")
    masks = _check(f"{name}.masks", m.masks, (n, h, w)).astype(bool)
    scale_mat = _check(f"{name}.scale_mat", m.scale_mat, (4, 4)).astype(np.float64)
    d = root / m.name
    for sub in ("masks", {"polarizer_angles": "images", "aolp_png": "aolp"}.get(m.kind, m.kind)):
        (d / sub).mkdir(parents=True)
    cams: dict[str, np.ndarray] = {}
    for i, c in enumerate(m.cameras):
        cams[f"world_mat_{i}"] = c.world_mat
        cams[f"scale_mat_{i}"] = scale_mat
    np.savez(d / "cameras.npz", **cams)
    entry = {k: v for k, v in m.meta.items() if k not in ("polarizer_angles_deg",)}
    entry.update(kind=m.kind, width=w, height=h, views=n)
    write_view = _view_writer(m, entry, name, (n, h, w))
    for i in tqdm(range(n), desc=f"writing {m.name}", unit="view", leave=False, disable=None):
        _imwrite(L.mask_path(d, i), masks[i].astype(np.uint8) * 255)
        write_view(d, i)
    return entry


def _view_writer(m: Modality, entry: dict[str, Any], name: str, nhw: tuple[int, int, int]):
    n, h, w = nhw
    if m.kind == "stokes":
        stokes = _check(f"{name}.stokes", m.stokes, (n, h, w, 3)).astype(np.float32)
        return lambda d, i: np.save(L.stokes_path(d, i), stokes[i])
    if m.kind == "aolp_png":
        aolp = _check(f"{name}.aolp", m.aolp, (n, h, w)).astype(np.float64)
        masks = np.asarray(m.masks, bool)

        def write_aolp(d: Path, i: int) -> None:
            v = np.rint(np.mod(aolp[i], np.pi) / np.pi * L.AOLP_PNG_MAX) % (L.AOLP_PNG_MAX + 1)
            v = np.nan_to_num(v, nan=0.0).astype(np.uint16)
            alpha = masks[i].astype(np.uint16) * L.AOLP_PNG_MAX
            _imwrite(L.aolp_path(d, i), np.stack([v, v, v, alpha], axis=-1))

        return write_aolp
    angles = _check(f"{name}.angles_rad", m.angles_rad, (None,)).astype(np.float64)
    images = _check(f"{name}.images", m.images, (n, h, w, len(angles)))
    deg = [round(a) if abs(a - round(a)) < 1e-9 else a for a in np.rad2deg(angles).tolist()]
    if len({L.angle_tag(a) for a in deg}) != len(deg):
        raise InputError(f"{name}.angles_rad", f"two angles share a whole degree: {deg}")
    enc = L.parse_encoding(m.name, m.meta.get("encoding"), f"{name}.meta['encoding']")
    entry.update(polarizer_angles_deg=deg, encoding=enc.to_json())

    def write_images(d: Path, i: int) -> None:
        for k, a in enumerate(deg):
            stored = enc.encode(images[i, ..., k])
            if enc.dtype != "float32":  # say so in scene.json when counts saturate
                n_clip = enc.n_clipped(images[i, ..., k])
                if n_clip:
                    entry["saturated_pixels"] = entry.get("saturated_pixels", 0) + n_clip
            p = L.image_path(d, i, a, enc.file)
            if enc.file == "tiff":
                tifffile.imwrite(p, stored)
            else:
                _imwrite(p, stored)

    return write_images


def _imwrite(p: Path, img: np.ndarray) -> None:
    # cv2 stores colour as BGR(A); callers pass channel-symmetric data or masks
    if not cv2.imwrite(str(p), img):
        raise SceneError(p, "could not be written")


def _write_gt(root: Path, scene: Scene, gt_mesh: Any) -> None:
    gt = root / "gt"
    src = gt_mesh if gt_mesh is not None else scene.gt.mesh_path
    if src is not None:
        gt.mkdir(exist_ok=True)
        if isinstance(src, (str, Path)):
            import trimesh

            src = trimesh.load(src, force="mesh")
        src.export(gt / "mesh.ply")
    for attr, fname in L.GT_VERTEX_FILES.items():
        values = getattr(scene.gt, attr, None)
        if values is None:
            continue
        if src is None:
            raise InputError(f"scene.gt.{attr}", "needs gt/mesh.ply (the mesh it follows)")
        values = _check(f"scene.gt.{attr}", values, (len(src.vertices),))
        dtype = np.complex128 if np.iscomplexobj(values) else np.float64
        np.save(gt / fname, values.astype(dtype))
    for mname, normals in (
        ("thermal", scene.gt.thermal_normals),
        ("visible", getattr(scene.gt, "visible_normals", None)),
    ):
        m = getattr(scene, mname)
        if normals is None or m is None:
            continue
        normals = _check(f"scene.gt.{mname}_normals", normals, (m.n_views, m.height, m.width, 3))
        (gt / f"{mname}_normals").mkdir(parents=True, exist_ok=True)
        for i in range(m.n_views):
            np.save(L.normals_path(root, mname, i), normals[i].astype(np.float32))
