"""Procedural stress shapes: the features that break reconstructions, made in code.

Each shape is a closed surface of revolution (:func:`tpmvs.simulate.objects.revolve`),
so it is watertight and in one piece, z-up and standing on z = 0. Widths of thin
parts are given in *pixels at the default camera*: ``tpmvs simulate`` places the
camera so that the object's bounding sphere spans ``fill`` (0.7) of the shorter
image side (256 px), which makes one pixel ``diag / PX_PER_DIAG`` of the object's
bounding-box diagonal, whatever the object's size.

- ``spindle``: a thin rod of 3, 2 and 1 px width standing on a wide flat base that
  sits on the turntable (thin parts, a base, a sharp base edge).
- ``finned``: a cylinder with twelve radial fins 1, 2 and 3 px thick (thin plates,
  sharp roots and tips).
- ``cup``: a deep cup, deeper than wide, with a thin wall and a sharp rim (a deep
  concavity whose floor no camera at 20° sees).
- ``grooved``: V-grooves of 3, 6 and 12 px width, a sharp ledge and a cone with a
  sharp apex (creases and grooves).
- ``relief``: an egg with a flat base and bumps at three scales (periods of about
  40, 14 and 5 px) in three bands (fine relief).

Creases are rounded with fillets of about a third of a pixel, so vertex-interpolated
normals turn within a pixel: as sharp as the camera can tell.
"""

from __future__ import annotations

import itertools

import numpy as np
import trimesh

from tpmvs.simulate.objects import DEFAULT_PX_PER_DIAG, STRESS_SHAPES, revolve

STRESS = STRESS_SHAPES

PX_PER_DIAG = DEFAULT_PX_PER_DIAG
"""Pixels across the bounding-box diagonal at the default camera (about 179): the
bounding sphere (radius ``r``) spans 0.7·256 px, so the camera is at ``r / sin(half)``
and one pixel there is ``r / (f sin(half))`` with f = 1250 px."""


def px(diag: float, n: float = 1.0) -> float:
    """``n`` pixels at the default camera, in the units of an object of diagonal ``diag``."""
    return n * diag / PX_PER_DIAG


def _polyline(points: list[tuple[float, float]], fillet: float, n_arc: int = 6) -> np.ndarray:
    """A profile through ``points`` (r, z) whose interior corners are rounded by circular
    arcs of radius ``fillet`` (smaller where a segment is too short), densely sampled."""
    p = np.asarray(points, dtype=np.float64)
    out = [p[0]]
    for i in range(1, len(p) - 1):
        a, b, c = p[i - 1], p[i], p[i + 1]
        u, v = (a - b) / np.linalg.norm(a - b), (c - b) / np.linalg.norm(c - b)
        cos = float(np.clip(u @ v, -1, 1))
        half = 0.5 * np.arccos(cos)
        if half > np.pi / 2 - 1e-6:  # straight: no corner
            out.append(b)
            continue
        rad = min(fillet, 0.45 * min(np.linalg.norm(a - b), np.linalg.norm(c - b)) * np.tan(half))
        d = rad / np.tan(half)  # tangent points at distance d from the corner
        t0, t1 = b + u * d, b + v * d
        bis = (u + v) / np.linalg.norm(u + v)
        centre = b + bis * rad / np.sin(half)
        a0 = np.arctan2(*(t0 - centre)[::-1])
        a1 = np.arctan2(*(t1 - centre)[::-1])
        da = (a1 - a0 + np.pi) % (2 * np.pi) - np.pi
        ang = a0 + da * np.linspace(0, 1, n_arc)
        out.extend(centre + rad * np.stack([np.cos(ang), np.sin(ang)], 1))
    out.append(p[-1])
    return _resample(np.asarray(out))


def _resample(p: np.ndarray, max_step: float = 0.01) -> np.ndarray:
    """Insert points so that no profile segment is longer than ``max_step``."""
    out = [p[0]]
    for a, b in itertools.pairwise(p):
        k = int(np.ceil(np.linalg.norm(b - a) / max_step))
        out.extend(a + (b - a) * t for t in np.linspace(0, 1, k + 1)[1:])
    return np.asarray(out)


def _diag(r_max: float, h: float) -> float:
    return float(np.sqrt(8 * r_max**2 + h**2))


def _spindle() -> trimesh.Trimesh:
    rb, h = 0.35, 1.0
    d = _diag(rb, h)
    w3, w2, w1 = px(d, 1.5), px(d, 1.0), px(d, 0.5)  # radii of the 3, 2, 1 px segments
    f = px(d, 0.33)
    pts = [
        (0.0, 0.0), (rb, 0.0), (rb, 0.06), (0.12, 0.09), (w3, 0.11),
        (w3, 0.42), (w2, 0.44), (w2, 0.70), (w1, 0.72), (w1, 0.985), (0.0, h),
    ]  # fmt: skip
    return revolve(_polyline(pts, f), 128)


def _finned() -> trimesh.Trimesh:
    r, fin, h = 0.3, 0.12, 0.8
    d = _diag(r + fin, h)
    prof = _polyline([(0.0, 0.0), (r, 0.0), (r, h), (0.0, h)], 0.02)
    widths = np.repeat([1.0, 2.0, 3.0], 4)  # px, fin thickness at mid-height
    centres = np.arange(12) * 2 * np.pi / 12
    r_mid = r + fin / 2
    soft = px(d, 0.15) / r_mid  # angular softness of the fin walls

    def relief(th, z):
        out = np.zeros_like(th)
        for c, w in zip(centres, widths, strict=True):
            half = 0.5 * px(d, w) / r_mid
            dist = np.abs((th - c + np.pi) % (2 * np.pi) - np.pi)
            out = np.maximum(out, 0.5 * (1 - np.tanh((dist - half) / soft)))
        band = 0.5 * (np.tanh((z - 0.12) / 0.015) - np.tanh((z - 0.68) / 0.015))
        return 1.0 + (fin / r) * out * band

    return revolve(prof, 1536, relief)


def _cup() -> trimesh.Trimesh:
    ro, h, wall, floor = 0.3, 0.9, 0.04, 0.1
    d = _diag(ro, h)
    f = px(d, 0.33)
    ri = ro - wall
    pts = [(0.0, 0.0), (ro, 0.0), (ro, h), (ri, h), (ri, floor), (0.0, floor)]
    return revolve(_polyline(pts, f), 192)


def _grooved() -> trimesh.Trimesh:
    r, h = 0.3, 1.0
    d = _diag(0.36, h)
    f = px(d, 0.33)
    pts = [(0.0, 0.0), (r, 0.0)]
    z = 0.12
    for w in (3.0, 6.0, 12.0):  # V-grooves, depth half the width
        ww = px(d, w)
        pts += [(r, z), (r - ww / 2, z + ww / 2), (r, z + ww)]
        z += ww + 0.1
    pts += [(r, 0.62), (0.36, 0.62), (0.36, 0.70), (0.0, h)]  # ledge, then a cone
    return revolve(_polyline(pts, f), 256)


def _relief() -> trimesh.Trimesh:
    r, h = 0.4, 1.0
    t = np.linspace(0.0, np.pi, 400)[1:-1]
    side = np.stack([r * np.sin(t) ** 0.8, 0.5 * h * (1 - np.cos(t))], 1)
    base = 0.12  # a flat base: the egg is cut where z < base
    side = side[side[:, 1] > base]
    r0 = float(np.interp(base, side[:, 1], side[:, 0]))
    disc = np.linspace(0, r0, 20)[:-1]
    prof = np.concatenate([np.stack([disc, np.full_like(disc, base)], 1), side, [[0.0, h]]])
    prof[:, 1] -= base

    def relief(th, z):
        zz = z / (h - base)
        out = np.ones_like(th)
        for k, amp, lo, hi in (
            (8, 0.025, 0.1, 0.38),
            (24, 0.012, 0.4, 0.62),
            (72, 0.006, 0.64, 0.9),
        ):
            env = np.clip(np.sin(np.pi * (zz - lo) / (hi - lo)), 0, None) * ((zz > lo) & (zz < hi))
            out += amp * env * np.sin(k * th) * np.sin(k * 0.5 * np.pi * zz)
        return out

    return revolve(prof, 768, relief)


MAKERS = {
    "spindle": _spindle,
    "finned": _finned,
    "cup": _cup,
    "grooved": _grooved,
    "relief": _relief,
}
