"""Read MVAS data folders as they are (Cao et al., CVPR 2023, repo xucao-42/mvas).

An MVAS object folder holds ``input_azimuth_maps/*.png`` — 16-bit PNGs, azimuth
= value·π/65535 measured from +u towards +v (SPEC §1's AoLP convention), RGB
identical, alpha = mask — and its cameras in one of two forms:

* DiLiGenT-MV: ``params.json`` (``"K"``, for the cropped maps) and
  ``Calib_Results.mat`` (``Rc_<i>``, ``Tc_<i>`` world-to-camera), maps
  ``view_<i>.png`` with i from 1;
* PANDORA / SymPS: a COLMAP model in ``sparse/0/``; the maps are
  ``<image stem>.png`` or ``view_<k>.png`` (k-th image by number, from 1), masks
  from the alpha channel or ``mask/<image stem>.png``; maps smaller than the
  COLMAP images by an integer factor get their intrinsics scaled to match.

The result is a visible-only :class:`~tpmvs.data.types.Scene` of kind
``"aolp_png"`` whose ``scale_mat`` bounds the visual hull of the masks.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from tpmvs._safe_json import read_json
from tpmvs.data import files as F
from tpmvs.data.colmap import read_colmap
from tpmvs.data.hull import visual_hull_scale_mat
from tpmvs.data.problems import Reporter
from tpmvs.data.types import FORMAT, Modality, Scene
from tpmvs.errors import InputError, SceneError
from tpmvs.geometry import Camera

MAPS = "input_azimuth_maps"


def is_mvas_folder(root: Path) -> bool:
    """True for a folder laid out as MVAS's data (``input_azimuth_maps/``)."""
    return (Path(root) / MAPS).is_dir()


def _number(name: str) -> tuple[int, str]:
    digits = re.search(r"(\d+)$", Path(name).stem)
    return (int(digits.group(1)) if digits else -1, name)


def _diligent(root: Path) -> tuple[list[Path], list[tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    from scipy.io import loadmat

    try:
        K = np.asarray(read_json(root / "params.json")["K"], np.float64)[:3, :3]
    except (KeyError, ValueError, TypeError) as e:
        raise SceneError(root / "params.json", f"has no readable 'K' ({e})") from None
    mat = loadmat(root / "Calib_Results.mat")
    maps = sorted((root / MAPS).glob("view_*.png"), key=lambda p: _number(p.name))
    poses = []
    for p in maps:
        i = _number(p.name)[0]
        if f"Rc_{i}" not in mat or f"Tc_{i}" not in mat:
            raise SceneError(root / "Calib_Results.mat", f"has no Rc_{i}/Tc_{i} for {p.name}")
        poses.append((K, np.asarray(mat[f"Rc_{i}"], float), np.asarray(mat[f"Tc_{i}"], float)))
    return maps, poses


def _colmap(root: Path, rep: Reporter):
    names, cams, distorted = read_colmap(root / "sparse" / "0")
    if distorted:
        rep.warn(root / "sparse" / "0", "has lens distortion, which is ignored")
    order = sorted(range(len(names)), key=lambda j: _number(names[j]))
    maps, poses, sizes = [], [], []
    for k, j in enumerate(order, start=1):
        stem = Path(names[j]).stem
        p = root / MAPS / f"{stem}.png"
        maps.append(p if p.is_file() else root / MAPS / f"view_{k}.png")
        poses.append((cams[j].K, cams[j].R, cams[j].t))
        sizes.append((cams[j].width, cams[j].height))
    return maps, poses, sizes


def _fit_intrinsics(K: np.ndarray, full: tuple[int, int], w: int, h: int) -> np.ndarray | None:
    """Scale ``K`` of a ``full`` = (W, H) image to a map of w×h (integer factor)."""
    s = full[0] / w
    if full == (w, h) or not (s == round(s) and full[1] == h * s):
        return K if full == (w, h) else None
    K = K.copy()
    K[:2, :2] /= s
    K[:2, 2] = (K[:2, 2] + 0.5) / s - 0.5  # pixel centres at integers, SPEC §1
    return K


def read_mvas(root: Path, rep: Reporter) -> Scene | None:
    """Read an MVAS object folder (see the module docstring)."""
    root = Path(root)
    sizes = None
    try:
        if (root / "Calib_Results.mat").is_file():
            maps, poses = _diligent(root)
        elif (root / "sparse" / "0").is_dir():
            maps, poses, sizes = _colmap(root, rep)
        else:
            maps = None
    except SceneError as e:
        rep.error(e.path, e.fault)
        return None
    except (OSError, ValueError) as e:  # scipy's loadmat on a broken .mat
        rep.error(root / "Calib_Results.mat", f"cannot be read ({type(e).__name__}: {e})")
        return None
    if maps is None:
        rep.error(
            root,
            "MVAS folder without cameras: needs Calib_Results.mat + params.json "
            "(DiLiGenT-MV) or sparse/0/ (COLMAP)",
        )
        return None
    if not maps:
        rep.error(root / MAPS, "holds no azimuth maps")
        return None
    first = F._load_pixels(maps[0], rep)
    if first is None:
        return None
    h, w = first.shape[:2]
    cams, aolps, masks = [], [], []
    for i, (p, (K, R, t)) in enumerate(zip(maps, poses)):
        if sizes is not None:
            K = _fit_intrinsics(K, sizes[i], w, h)
            if K is None:
                rep.error(p, f"is {w}x{h}, not its COLMAP image size {sizes[i]} over an integer")
                continue
        aolp, alpha = F.read_aolp_png(p, w, h, rep)
        mp = root / "mask" / p.name
        mask = alpha if alpha is not None else F.read_mask(mp, w, h, rep) if mp.exists() else None
        if aolp is None:
            continue
        if mask is None or not mask.any():
            rep.error(p, "has no mask: an empty or missing alpha channel and no mask/ file")
            continue
        cams.append(Camera(K=K, R=R, t=np.reshape(t, 3), width=w, height=h))
        aolps.append(aolp)
        masks.append(mask)
    if rep.n_errors:
        return None
    try:
        scale_mat = visual_hull_scale_mat(cams, np.stack(masks))
    except InputError as e:
        rep.error(root, f"cameras and masks do not agree: {e.fault}")
        return None
    entry = {
        "kind": "aolp_png",
        "width": w,
        "height": h,
        "views": len(cams),
        "files": [p.name for p in maps],
    }
    meta = {
        "format": FORMAT,
        "units": "as calibrated",
        "source": "mvas",
        "modalities": {"visible": entry},
    }
    vis = Modality(
        "visible",
        cams,
        scale_mat,
        np.stack(masks),
        aolp=np.stack(aolps),
        kind="aolp_png",
        meta=entry,
    )
    return Scene(root, meta, None, vis)
