"""Read COLMAP's sparse model (``cameras.bin``/``images.bin`` or the ``.txt``
pair) into pinhole cameras, as the PANDORA and SymPS folders of MVAS store them.

Formats as documented by COLMAP ("Output format"): binary little-endian,
quaternions ``(qw, qx, qy, qz)`` of the world-to-camera rotation, OpenCV camera
frame (the convention of SPEC §1). Lens distortion is not modelled here.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from tpmvs.errors import SceneError
from tpmvs.geometry import Camera

# model id -> (name, number of parameters); focal/principal point come first
MODELS = {
    0: ("SIMPLE_PINHOLE", 3),
    1: ("PINHOLE", 4),
    2: ("SIMPLE_RADIAL", 4),
    3: ("RADIAL", 5),
    4: ("OPENCV", 8),
    5: ("OPENCV_FISHEYE", 8),
    6: ("FULL_OPENCV", 12),
    7: ("FOV", 5),
    8: ("SIMPLE_RADIAL_FISHEYE", 4),
    9: ("RADIAL_FISHEYE", 5),
    10: ("THIN_PRISM_FISHEYE", 12),
}


def qvec_to_rotmat(q: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation of the unit quaternion ``(w, x, y, z)``."""
    w, x, y, z = np.asarray(q, np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _intrinsics(model: str, p: list[float]) -> tuple[np.ndarray, bool]:
    """``K`` and whether the model has distortion terms that are not zero."""
    if model in (
        "SIMPLE_PINHOLE",
        "SIMPLE_RADIAL",
        "RADIAL",
        "FOV",
        "SIMPLE_RADIAL_FISHEYE",
        "RADIAL_FISHEYE",
    ):
        fx = fy = p[0]
        cx, cy, rest = p[1], p[2], p[3:]
    else:
        fx, fy, cx, cy, rest = p[0], p[1], p[2], p[3], p[4:]
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return K, any(abs(r) > 0 for r in rest)


def _read_bin(folder: Path) -> tuple[dict, list]:
    cams, images = {}, []
    with open(folder / "cameras.bin", "rb") as f:
        (n,) = struct.unpack("<Q", f.read(8))
        for _ in range(n):
            cid, mid, w, h = struct.unpack("<iiQQ", f.read(24))
            name, k = MODELS[mid]
            cams[cid] = (name, int(w), int(h), list(struct.unpack(f"<{k}d", f.read(8 * k))))
    with open(folder / "images.bin", "rb") as f:
        (n,) = struct.unpack("<Q", f.read(8))
        for _ in range(n):
            iid, *qt, cid = struct.unpack("<i7di", f.read(64))
            name = b""
            while (ch := f.read(1)) not in (b"\x00", b""):
                name += ch
            (n2d,) = struct.unpack("<Q", f.read(8))
            f.seek(24 * n2d, 1)  # 2D points: x, y (double), point3D id (int64)
            images.append((iid, np.array(qt[:4]), np.array(qt[4:]), cid, name.decode()))
    return cams, images


def _read_txt(folder: Path) -> tuple[dict, list]:
    cams, images = {}, []
    for line in (folder / "cameras.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            cid, model, w, h, *p = line.split()
            cams[int(cid)] = (model, int(w), int(h), [float(v) for v in p])
    lines = [s for s in (folder / "images.txt").read_text().splitlines() if not s.startswith("#")]
    for line in lines[::2]:  # every image line is followed by its 2D-point line
        if line.strip():
            iid, *qt, cid, name = line.split()
            qt = [float(v) for v in qt]
            images.append((int(iid), np.array(qt[:4]), np.array(qt[4:]), int(cid), name))
    return cams, images


def read_colmap(folder: str | Path) -> tuple[list[str], list[Camera], bool]:
    """Registered images of a COLMAP model folder, in COLMAP's image-id order.

    Returns:
        Image names, one :class:`~tpmvs.geometry.Camera` each, and whether any
        camera has non-zero distortion (ignored here).

    Raises:
        SceneError: if the folder holds neither model format or a file is truncated.
    """
    folder = Path(folder)
    try:
        if (folder / "cameras.bin").is_file():
            cams, images = _read_bin(folder)
        elif (folder / "cameras.txt").is_file():
            cams, images = _read_txt(folder)
        else:
            raise SceneError(folder, "holds no cameras.bin or cameras.txt (COLMAP model)")
        names, out, distorted = [], [], False
        for _, q, t, cid, name in sorted(images, key=lambda im: im[0]):
            model, w, h, p = cams[cid]
            K, d = _intrinsics(model, p)
            distorted |= d
            out.append(Camera(K=K, R=qvec_to_rotmat(q), t=t.astype(np.float64), width=w, height=h))
            names.append(name)
    except (struct.error, KeyError, ValueError, IndexError) as e:
        raise SceneError(folder, f"COLMAP model cannot be read ({type(e).__name__}: {e})") from None
    return names, out, distorted
