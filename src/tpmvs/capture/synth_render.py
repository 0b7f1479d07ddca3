"""Rendering of planar boards and a polarized hot sphere through a distorted pinhole
camera, for synthetic captures with known ground truth (tests, docs example).

Each output pixel (u, v) covers ``[u-½, u+½] × [v-½, v+½]``; it averages ``ss²``
samples whose *distorted* positions are undistorted with OpenCV's iterative
inverse, so the images obey exactly the model that ``cv2.calibrateCamera`` fits.
"""

from __future__ import annotations

import cv2
import numpy as np

from tpmvs.capture.boards import BoardSpec
from tpmvs.capture.turntable import MarkerBoard


class SampleGrid:
    """Undistorted normalised rays of the ``ss × ss`` samples of every pixel.

    Attributes:
        xy: ``(H*ss, W*ss, 2)`` normalised pinhole coordinates ``K⁻¹ [u, v, 1]``
            of each distorted sample.
    """

    def __init__(
        self, K: np.ndarray, dist: np.ndarray, width: int, height: int, ss: int = 3
    ) -> None:
        self.K, self.dist, self.width, self.height, self.ss = K, dist, width, height, ss
        off = (np.arange(ss) + 0.5) / ss - 0.5
        u = (np.arange(width)[:, None] + off).ravel()
        v = (np.arange(height)[:, None] + off).ravel()
        uu, vv = np.meshgrid(u, v)
        pts = np.stack([uu, vv], -1).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 40, 1e-12)
        xy = cv2.undistortPoints(pts, K, dist, None, None, None, crit)
        self.xy = xy.reshape(height * ss, width * ss, 2).astype(np.float64)

    def reduce(self, samples: np.ndarray) -> np.ndarray:
        """Average ``(H*ss, W*ss, ...)`` samples into ``(H, W, ...)`` pixels."""
        s = self.ss
        sh = samples.shape
        return samples.reshape(self.height, s, self.width, s, *sh[2:]).mean(axis=(1, 3))


def plane_lookup(grid: SampleGrid, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Board coordinates ``(H*ss, W*ss, 2)`` (metres) hit by each sample's ray, for a
    board with board-to-camera pose ``R``, ``t`` (NaN behind the camera)."""
    Hi = np.linalg.inv(np.column_stack([R[:, 0], R[:, 1], t]))  # board (x, y, 1) <- image
    x, y = grid.xy[..., 0], grid.xy[..., 1]
    h = [Hi[r, 0] * x + Hi[r, 1] * y + Hi[r, 2] for r in range(3)]
    xy = np.stack([h[0] / h[2], h[1] / h[2]], axis=-1)
    xy[h[2] <= 0] = np.nan
    return xy


def board_texture(board: BoardSpec, ppm: float, margin_m: float) -> tuple[np.ndarray, float]:
    """Float image (1 = board surface, 0 = holes / black squares) of ``board`` at
    ``ppm`` pixels per metre; texture pixel (0, 0) sits at board (-margin, -margin)."""
    obj = board.object_points()[:, :2]
    ext = obj.max(0) + 2 * margin_m + (board.spacing_m if board.kind == "checkerboard" else 0)
    w, h = (np.ceil(ext * ppm)).astype(int) + 1
    tex = np.ones((h, w), np.float32)
    if board.kind == "checkerboard":  # evaluated at texel centres, so corners are exact
        s = board.spacing_m
        by, bx = (np.mgrid[0:h, 0:w] + 0.5) / ppm - margin_m
        i, j = np.floor(by / s), np.floor(bx / s)
        inside = (i >= -1) & (i < board.rows) & (j >= -1) & (j < board.cols)
        tex[inside & ((i + j) % 2 == 0)] = 0.0
    else:
        r = board.circle_radius_m() * ppm
        for x, y in obj:
            c = (round(((x + margin_m) * ppm - 0.5) * 16), round(((y + margin_m) * ppm - 0.5) * 16))
            cv2.circle(tex, c, round(r * 16), 0.0, -1, lineType=cv2.LINE_AA, shift=4)
    return tex, margin_m


def marker_texture(markers: MarkerBoard, ppm: float) -> tuple[np.ndarray, float]:
    """ArUco board image (0..1) at ``ppm``, white margin of one marker separation."""
    sx, sy = markers.size_m
    margin = markers.marker_separation_m
    size = (round((sx + 2 * margin) * ppm), round((sy + 2 * margin) * ppm))
    img = markers.cv_board().generateImage(size, marginSize=round(margin * ppm))
    return img.astype(np.float32) / 255.0, margin


def render_texture(
    grid: SampleGrid,
    tex: np.ndarray,
    margin_m: float,
    ppm: float,
    R: np.ndarray,
    t: np.ndarray,
    outside: float,
) -> np.ndarray:
    """``(H, W)`` image of a textured board (values of ``tex``, ``outside`` off it)."""
    xy = plane_lookup(grid, R, t)
    m = ((xy + margin_m) * ppm - 0.5).astype(np.float32)  # texel centres at integers
    m = np.nan_to_num(m, nan=-1e6)
    out = cv2.remap(
        tex,
        m[..., 0],
        m[..., 1],
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=outside,
    )
    return grid.reduce(out)


def render_sphere_stokes(
    grid: SampleGrid,
    R: np.ndarray,
    t: np.ndarray,
    center: np.ndarray,
    radius: float,
    s0_object: float,
    s0_background: float,
    dolp_max: float = 0.2,
    eta: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Stokes image of an emitting sphere (world-to-camera ``R``, ``t``).

    Closed-form stand-in for thermal emission: AoLP = φ (normal azimuth in the
    camera frame, SPEC §1), DoLP = ``dolp_max sin²θ``, s0 constant on the sphere.
    With ``eta``, Kirchhoff emission in an unpolarized room instead: the excess over
    the room falls with the emissivity, ``(s0_object − s0_background) ε(θ)/ε(0)``,
    and its DoLP is the emission's (:func:`~tpmvs.physics.emission.emission_dolp`).

    Returns:
        ``(H, W, 3)`` Stokes averaged over each pixel and the ``(H, W)`` coverage
        fraction of the sphere.
    """
    c = R @ center + t
    d = np.concatenate([grid.xy, np.ones_like(grid.xy[..., :1])], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    b = d @ c
    disc = b**2 - (c @ c - radius**2)
    hit = disc > 0
    s = np.where(hit, b - np.sqrt(np.maximum(disc, 0)), 0.0)
    n = s[..., None] * d - c
    n /= radius
    cos_t = np.clip(-(n * d).sum(-1), 0, 1)
    phi = np.arctan2(n[..., 1], n[..., 0])
    if eta is None:
        p = dolp_max * (1 - cos_t**2)
        level, polarized = np.full_like(p, s0_object), s0_object * p
    else:
        from tpmvs.physics.emission import emission_dolp
        from tpmvs.physics.mueller import emission_mueller

        theta = np.arccos(cos_t)
        eps = (
            emission_mueller(theta, eta)[..., 0, 0] / emission_mueller(np.zeros(()), eta)[..., 0, 0]
        )
        excess = (s0_object - s0_background) * eps
        level, polarized = s0_background + excess, excess * emission_dolp(theta, eta)
    st = np.stack([level, polarized * np.cos(2 * phi), polarized * np.sin(2 * phi)], -1)
    bg = np.array([s0_background, 0.0, 0.0])
    st = np.where(hit[..., None], st, bg)
    return grid.reduce(st), grid.reduce(hit.astype(np.float64))
