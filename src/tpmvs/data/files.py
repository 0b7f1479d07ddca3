"""Readers of the single files of a scene folder. Each checks what it reads,
reports faults to a :class:`~tpmvs.data.problems.Reporter` naming the file, and
returns None where nothing usable could be read.
"""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import tifffile

from tpmvs._limits import check_image_header
from tpmvs.data import layout as L
from tpmvs.data.problems import Reporter
from tpmvs.errors import InputError, SceneError
from tpmvs.geometry import Camera


def _load_pixels(p: Path, rep: Reporter, hw: tuple[int, int] | None = None) -> np.ndarray | None:
    if not p.is_file():
        rep.error(p, "is missing")
        return None
    try:  # a 50000x50000 file is refused from its header, before decoding
        check_image_header(p, hw)
    except SceneError as e:
        rep.error(e.path, e.fault)
        return None
    try:
        if p.suffix.lower() in (".tif", ".tiff"):
            return np.asarray(tifffile.imread(p))
        if p.suffix == ".npy":
            return np.load(p, allow_pickle=False)
    except Exception as e:  # any decoder failure is a fault of the file
        rep.error(p, f"cannot be read ({type(e).__name__}: {e})")
        return None
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if img is None:
        rep.error(p, "cannot be read as an image")
    return img


def _check_size(p: Path, a: np.ndarray, w: int, h: int, rep: Reporter) -> bool:
    if a.shape[:2] != (h, w):
        rep.error(p, f"is {a.shape[1]}x{a.shape[0]} pixels, scene.json says {w}x{h}")
        return False
    return True


def _check_finite(p: Path, a: np.ndarray, rep: Reporter) -> bool:
    bad = ~np.isfinite(a)
    if bad.any():
        v, u = np.argwhere(bad.reshape(a.shape[0], a.shape[1], -1).any(-1))[0]
        rep.error(p, f"has {int(bad.sum())} non-finite values (first at pixel u={u}, v={v})")
        return False
    return True


def read_image(p: Path, enc: L.Encoding, w: int, h: int, rep: Reporter) -> np.ndarray | None:
    """One polarizer image -> ``(H, W)`` float32 in image units."""
    a = _load_pixels(p, rep, (h, w))
    if a is None:
        return None
    if a.ndim != 2:
        rep.error(p, f"must be a single-channel image, got an array of shape {a.shape}")
        return None
    if not _check_size(p, a, w, h, rep):
        return None
    if a.dtype != np.dtype(enc.dtype):
        rep.error(p, f"holds {a.dtype} pixels, scene.json's encoding says {enc.dtype}")
        return None
    if enc.dtype != "float32" and int(a.max()) > enc.max_count:
        rep.warn(p, f"has counts above {enc.max_count}, the maximum of {enc.bits} bits")
    v = enc.decode(a)
    return v if _check_finite(p, v, rep) else None


def read_mask(p: Path, w: int, h: int, rep: Reporter) -> np.ndarray | None:
    """``masks/<iii>.png`` (uint8, 0 outside, 255 inside) -> ``(H, W)`` bool."""
    a = _load_pixels(p, rep, (h, w))
    if a is None:
        return None
    if a.ndim != 2 or a.dtype != np.uint8:
        rep.error(p, f"must be a single-channel 8-bit PNG, got {a.dtype} of shape {a.shape}")
        return None
    if not _check_size(p, a, w, h, rep):
        return None
    if not np.isin(a, (0, 255)).all():
        rep.warn(p, "has values other than 0 and 255; pixels above 127 count as inside")
    m = a > 127
    if not m.any():
        rep.error(p, "is empty: no pixel on the object")
        return None
    if m.all():
        rep.warn(p, "covers the whole image: no background to constrain the silhouette")
    return m


def read_stokes(p: Path, w: int, h: int, rep: Reporter) -> np.ndarray | None:
    """``stokes/<iii>.npy`` or ``.tiff`` -> ``(H, W, 3)`` float32."""
    a = _load_pixels(p, rep, (h, w))
    if a is None:
        return None
    if a.ndim == 3 and a.shape[0] == 3 and a.shape[-1] != 3:  # planar TIFF
        a = np.moveaxis(a, 0, -1)
    if a.ndim != 3 or a.shape[-1] != 3:
        rep.error(p, f"must hold (H, W, 3) Stokes (s0, s1, s2), got shape {a.shape}")
        return None
    if not np.issubdtype(a.dtype, np.floating):
        rep.error(p, f"must hold floating-point Stokes values, got {a.dtype}")
        return None
    if not _check_size(p, a, w, h, rep):
        return None
    a = a.astype(np.float32, copy=False)
    return a if _check_finite(p, a, rep) else None


def read_aolp_png(
    p: Path, w: int, h: int, rep: Reporter
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """MVAS AoLP map (16-bit PNG, aolp = value·π/65535, alpha = mask).

    Returns:
        ``(H, W)`` float32 AoLP in [0, π) and the ``(H, W)`` bool alpha mask (None
        where the PNG has no alpha channel).
    """
    a = _load_pixels(p, rep, (h, w))
    if a is None:
        return None, None
    if a.dtype != np.uint16 or a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] not in (3, 4)):
        rep.error(p, f"must be a 16-bit grey, RGB or RGBA PNG, got {a.dtype} of shape {a.shape}")
        return None, None
    if not _check_size(p, a, w, h, rep):
        return None, None
    alpha = a[..., 3] > 0 if a.ndim == 3 and a.shape[2] == 4 else None
    v = a if a.ndim == 2 else a[..., 0]
    if a.ndim == 3 and not (a[..., :3] == v[..., None]).all():
        rep.warn(p, "has colour channels that differ; the first one is read as AoLP")
    aolp = np.mod(v.astype(np.float64) * np.pi / L.AOLP_PNG_MAX, np.pi)
    return aolp.astype(np.float32), alpha


def read_normals(p: Path, w: int, h: int, rep: Reporter) -> np.ndarray | None:
    """``gt/<modality>_normals/<iii>.npy`` -> ``(H, W, 3)`` float32 unit normals."""
    a = _load_pixels(p, rep, (h, w))
    if a is None:
        return None
    if a.ndim != 3 or a.shape[-1] != 3 or not _check_size(p, a, w, h, rep):
        rep.error(p, f"must hold (H, W, 3) = ({h}, {w}, 3) normals, got {a.shape}")
        return None
    a = a.astype(np.float32, copy=False)
    if np.isinf(a).any():
        rep.error(p, "has infinite values (use NaN off the object)")
        return None
    norm = np.linalg.norm(a, axis=-1)
    ok = np.isfinite(norm)
    if ok.any() and np.abs(norm[ok] - 1).max() > 1e-3:
        rep.error(p, f"has normals of length {norm[ok].min():.4g}..{norm[ok].max():.4g}, not 1")
        return None
    return a


def read_cameras(
    p: Path, n: int, w: int, h: int, rep: Reporter
) -> tuple[list[Camera] | None, np.ndarray | None]:
    """``cameras.npz`` -> ``n`` cameras and the common ``(4, 4)`` ``scale_mat``."""
    if not p.is_file():
        rep.error(p, "is missing")
        return None, None
    try:
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: np.asarray(z[k]) for k in z.files}
    except Exception as e:
        rep.error(p, f"cannot be read as .npz ({type(e).__name__}: {e})")
        return None, None
    for k, a in arrays.items():  # strings, complex numbers: refused, not cast
        if re.fullmatch(r"(world|scale)_mat_\d+", k) and a.dtype.kind not in "fiu":
            rep.error(p, f"{k} must hold real numbers, got dtype {a.dtype}")
            return None, None
    views = {int(k.rsplit("_", 1)[1]) for k in arrays if re.fullmatch(r"world_mat_\d+", k)}
    extra = sorted(views - set(range(n)))
    if extra:
        rep.error(p, f"holds world_mat_{extra[0]} beyond the views = {n} of scene.json")
    cams: list[Camera] = []
    scale_mat = None
    for i in range(n):
        if f"world_mat_{i}" not in arrays:
            rep.error(p, f"has no world_mat_{i} (scene.json says views = {n})")
            continue
        try:  # Camera.from_world_mat runs geometry.decompose_world_mat
            cams.append(Camera.from_world_mat(arrays[f"world_mat_{i}"], w, h))
        except InputError as e:
            rep.error(p, f"world_mat_{i}: {e.fault}")
        except (np.linalg.LinAlgError, ValueError, OverflowError) as e:  # e.g. 1e253 entries
            rep.error(p, f"world_mat_{i}: not a usable camera matrix ({e})")
        s = arrays.get(f"scale_mat_{i}")
        if s is None:
            rep.error(p, f"has no scale_mat_{i}")
        elif s.shape != (4, 4) or not np.isfinite(s).all() or abs(np.linalg.det(s)) < 1e-300:
            rep.error(p, f"scale_mat_{i} must be a finite invertible (4, 4) matrix")
        elif scale_mat is None:
            scale_mat = s.astype(np.float64)
        elif not np.allclose(s, scale_mat, rtol=1e-9, atol=1e-12 * np.abs(scale_mat).max()):
            rep.error(p, f"scale_mat_{i} differs from the first one: it must be the same for all")
    if len(cams) != n or scale_mat is None:
        return None, None
    _warn_geometry(p, cams, scale_mat, rep)
    return cams, scale_mat


def _warn_geometry(p: Path, cams: list[Camera], scale_mat: np.ndarray, rep: Reporter) -> None:
    if not np.allclose(scale_mat[3], (0, 0, 0, 1)):
        rep.warn(p, "scale_mat's last row is not (0, 0, 0, 1): not a similarity")
    inv = np.linalg.inv(scale_mat)
    for i, c in enumerate(cams):
        x = inv @ np.append(c.center, 1.0)
        if np.linalg.norm(x[:3] / x[3]) <= 1.0:
            rep.warn(p, f"camera {i} lies inside the bounding sphere of scale_mat")
            return
