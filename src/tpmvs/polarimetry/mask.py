"""Object masks from thermal images: a cut between the background's and the object's
levels in s0, its edge decided by coverage where the Stokes image is given, then
clean-up that keeps thin parts and the gaps between them.

A heated object against a room-temperature background is bright in s0. Otsu's
threshold splits the image into two classes; their medians are the background's
level ``b`` and the object's level ``o``, and a pixel is the object's where
``(s0 − b) / (o − b) > level``.

Why ``level`` is 0.3 and not Otsu's own cut (about 0.5): at a smooth object's
limb the surface is seen at grazing angles, where its emissivity falls and the
room's reflection takes its place. Averaged over the outer half-pixel, the
emissivity is 0.68, 0.53 and 0.42 of its value at normal incidence for a limb
whose radius of curvature is 10, 24 and 50 pixels (Fresnel, η = 1.5). A pixel
half covered by the object then reads 0.2–0.34 of the full contrast, so a cut at
Otsu's half-way point drops a ring of pixels whose centre ray does hit the object,
and the masks shrink. On simulated captures of 11 objects with mixed silhouette
pixels (``tpmvs simulate --subpixels 3``) the rule below disagrees with the pixels'
coverage ≥ ½ in 2.9× fewer pixels than Otsu's cut with the old opening and closing
(4.8× with one ray per pixel); the level was chosen on two other objects
(``docs/capture.md``, "Masks from the thermal image").

Given the Stokes image, the pixels along the cut's edge are decided again, by the
share of each that the object covers (:func:`edge_coverage`). The cut cannot tell a
dark pixel the object mostly covers at a grazing angle from a pixel half over the
room at a sharp edge; the emission's DoLP can, since it gives the zenith, hence the
emissivity, of the part covered. η is fitted to the image (:func:`fit_emission`).
On 10 simulated objects not tuned on (it was tuned on spot, grooved, the sphere) it errs
in 6.6× fewer pixels than the cut with 3×3 rays, 2.7× with one ray; ``fast``
trained on its masks reconstructs as well as on the simulator's (1.00× in the
geometric mean). Not for a mosaic camera: demosaicing makes false polarization at
edges (``docs/capture.md``).

The clean-up no longer opens and closes the mask by default (``radius=0``):
an opening with a disk of radius r deletes every part narrower than 2r + 1
pixels (a rod, a fin, a bottle's neck seen far away), and a closing fills every
gap as narrow (between a flipper and a body). Only holes of at most ``max_hole``
pixels are filled (dead pixels), and only the ``keep`` largest connected
components are kept (a warm speck elsewhere in the room).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from tpmvs.errors import InputError
from tpmvs.physics._array import is_torch

DEFAULT_LEVEL = 0.3
"""Default cut between background (0) and object (1) levels; see the module's text."""


def _disk(radius: int) -> np.ndarray:
    r = np.arange(-radius, radius + 1)
    return (r[:, None] ** 2 + r[None, :] ** 2) <= radius**2


MIN_SEPARATION = 5.0
"""An object stands out when its level and the background's differ by at least this
many times the background's spread (1.4826 × its median absolute deviation). Pure
noise gives 2.3–3.0 and the simulated scenes 70–580. The object's own spread is not
used, so a gradient of 10 K along the object does not count against it. Below this
the mask is empty."""


def _levels(s0: np.ndarray, object_hotter: bool) -> tuple[float, float, float, float]:
    """Background level, object level, the background class's spread, and Otsu's
    threshold itself."""
    from skimage.filters import threshold_otsu

    if np.ptp(s0) == 0:
        raise InputError("s0", "is constant: no threshold separates object and background")
    t = float(threshold_otsu(s0))
    hi, lo = s0[s0 > t], s0[s0 <= t]
    mh, ml = float(np.median(hi)), float(np.median(lo))
    b, o, room = (ml, mh, lo) if object_hotter else (mh, ml, hi)
    return b, o, float(1.4826 * np.median(np.abs(room - b))), t


def contrast(s0: np.ndarray, object_hotter: bool = True) -> np.ndarray:
    """``(s0 − b) / (o − b)``: 0 at the background's level, 1 at the object's.

    ``b`` and ``o`` are the medians of the two classes of Otsu's threshold (for a
    colder object, ``o`` is the darker class's). Raises :class:`InputError` for a
    constant image.
    """
    b, o, _, _ = _levels(np.asarray(s0, dtype=np.float64), object_hotter)
    return (s0 - b) / (o - b)


def _fill_small_holes(m: np.ndarray, max_hole: int | None) -> np.ndarray:
    if max_hole == 0:
        return m
    filled = ndimage.binary_fill_holes(m)
    if max_hole is None:
        return filled
    holes, n = ndimage.label(filled & ~m)
    if n == 0:
        return m
    sizes = np.bincount(holes.ravel())
    small = sizes <= max_hole
    small[0] = False
    return m | small[holes]


EDGE_COVERAGE = 0.45
"""An edge pixel of a Stokes image is the object's where :func:`edge_coverage` says
the object covers at least this share of it. Below ½ because the estimate runs low
at a limb: the DoLP of a mixed pixel is weighted by emissivity, so the most grazing
part of what it sees, the darkest, counts least, and the emissivity read from it is
too high (on a noise-free closed-form sphere, by 0.05 of coverage near ½, for η 1.3,
1.5 and 2). Chosen on spot, grooved and the sphere (``docs/capture.md``)."""

EMISSIVITY_FLOOR = 0.4
""":func:`edge_coverage` reads the emissivity (relative to normal incidence) as at
least this (a zenith of about 85° at η 1.5): that close to grazing the DoLP no
longer tells the angle apart from noise, and a faint pixel would be read as a fully
covered grazing one. So a pixel showing less than ``EMISSIVITY_FLOOR × EDGE_COVERAGE``
of the full contrast (18 %) never joins the mask."""

ETA_RANGE = (1.2, 3.0)
"""Refractive indices :func:`fit_emission` searches (0.1 apart, then 0.02 about the
best)."""

FIT_WINDOW = 15
"""Side in pixels of the window over which :func:`fit_emission` compares a pixel with
its neighbours."""


MIN_FIT_PIXELS = 30
"""Fewer interior pixels than this and :func:`edge_coverage` does not fit (the mask
stays the cut at ``level``)."""

MAX_FIT_RESIDUAL = 0.05
"""A fit whose interior pixels stray from the emission model by more than this on
average (relative), or whose η lands on an end of ``ETA_RANGE``, is not trusted, and
the mask stays the cut at ``level``. Simulated captures fit to 0.002–0.026 (a hot
spot the most); random polarization, as in a visible image, to 0.058 at η = 3."""


@dataclass(frozen=True)
class EdgeFit:
    """How :func:`thermal_mask` treated the edge of one image (``return_fit=True``).

    ``by_coverage``: the edge pixels were decided by coverage; else the mask is the
    cut, for the ``reason`` given (``"s0 only"``, ``"nothing stands out"``, ``"too few
    interior pixels"``, ``"fit not trusted"``). ``eta`` and ``residual``: the fitted
    refractive index and its mean deviation (:func:`fit_emission`), where one was
    fitted; ``eta`` is the given one where it was given."""

    by_coverage: bool
    reason: str = ""
    eta: float | None = None
    residual: float | None = None


def _edge(m: np.ndarray) -> np.ndarray:
    """Pixels within one (8-connected) step of the boundary of ``m``, on both sides."""
    k = np.ones((3, 3), bool)
    return ndimage.binary_dilation(m, k) & ~ndimage.binary_erosion(m, k, border_value=1)


def _relative_emissivity(dolp: np.ndarray, eta: float) -> np.ndarray:
    """Emissivity ``ε(θ)/ε(0)`` at the zenith whose emission DoLP is ``dolp``."""
    from tpmvs.physics.emission import emission_zenith_from_dolp
    from tpmvs.physics.mueller import emission_mueller

    eps = emission_mueller(emission_zenith_from_dolp(dolp, eta), eta)[..., 0, 0]
    return eps / emission_mueller(np.zeros(()), eta)[..., 0, 0]


def _box_mean(q: np.ndarray, w: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean of ``q`` over the pixels where ``w`` in a ``size``² window, and their count."""
    n = ndimage.uniform_filter(w.astype(np.float64), size, mode="constant") * size * size
    s = ndimage.uniform_filter(np.where(w, q, 0.0), size, mode="constant") * size * size
    return s / np.maximum(n, 1e-9), n


def fit_emission(
    excess: np.ndarray, polarized: np.ndarray, interior: np.ndarray
) -> tuple[float, float]:
    """Fit the refractive index η of Kirchhoff emission to fully covered pixels.

    ``excess`` is each pixel's s0 above the room's level and ``polarized`` its
    ``|s1, s2|``; their ratio is the emission DoLP, which gives the zenith θ for an
    η (:func:`~tpmvs.physics.emission.emission_zenith_from_dolp`), and with θ the
    emissivity. A pixel at a steep zenith is darker than its neighbours facing the
    camera by exactly that emissivity only under the right η, so η is the one (in
    ``ETA_RANGE``, to 0.02) under which ``q = excess / (ε(θ)/ε(0))`` is most nearly
    equal to its mean over the interior pixels within ``FIT_WINDOW // 2`` px. The
    comparison is local so that a temperature gradient or a hot spot does not pull η.
    A pixel whose DoLP exceeds what emission reaches under η, ``(η² − 1)/(η² + 1)``,
    counts as a deviation of 1.

    Args:
        excess: ``(H, W)`` s0 minus the room's level (positive toward the object).
        polarized: ``(H, W)`` ``|s1, s2|``.
        interior: ``(H, W)`` bool, the pixels the object fully covers.

    Returns:
        ``(eta, residual)``: residual is the mean relative deviation of ``q`` from its
        local mean.
    """
    interior = np.asarray(interior, bool) & (excess > 0)
    dolp = np.where(interior, polarized / np.where(interior, excess, 1.0), 0.0)

    def residual(eta: float) -> float:
        q = excess / np.maximum(_relative_emissivity(dolp, eta), EMISSIVITY_FLOOR)
        local, _ = _box_mean(q, interior, FIT_WINDOW)
        dev = np.abs(q[interior] / local[interior] - 1)
        # a DoLP no emission under this η reaches counts as a full miss
        return float(np.mean(np.where(dolp[interior] > (eta**2 - 1) / (eta**2 + 1), 1.0, dev)))

    lo, hi = ETA_RANGE
    coarse = {round(e, 2): residual(e) for e in np.arange(lo, hi + 1e-9, 0.1)}
    e0 = min(coarse, key=coarse.get)
    fine = {
        round(e, 2): coarse.get(round(e, 2)) or residual(e)
        for e in np.arange(max(lo, e0 - 0.1), min(hi, e0 + 0.1) + 1e-9, 0.02)
    }
    eta = min(fine, key=fine.get)
    return eta, fine[eta]


def _edge_coverage(
    stokes: Any,
    mask: Any,
    object_hotter: bool = True,
    eta: float | None = None,
    background: float | None = None,
) -> tuple[np.ndarray | None, EdgeFit]:
    """:func:`edge_coverage`, and how it went."""
    st = np.asarray(stokes, np.float64)
    m = np.asarray(mask, bool)
    if st.ndim != 3 or st.shape[-1] != 3 or st.shape[:2] != m.shape:
        raise InputError("stokes", f"need (H, W, 3) beside a mask {m.shape}, got {st.shape}")
    if background is None:
        if m.all():
            return None, EdgeFit(False, "nothing stands out")
        background = float(np.median(st[..., 0][~m]))
    if not m.any():
        return None, EdgeFit(False, "nothing stands out")
    # work on the mask's box, grown by the widest window used (the rest is the room)
    full = np.zeros(m.shape)
    rows, cols = np.nonzero(m)
    pad = FIT_WINDOW // 2 + 2
    box = (
        slice(max(rows.min() - pad, 0), rows.max() + pad + 1),
        slice(max(cols.min() - pad, 0), cols.max() + pad + 1),
    )
    st, m = st[box], m[box]
    excess = (st[..., 0] - background) * (1.0 if object_hotter else -1.0)
    polarized = np.hypot(st[..., 1], st[..., 2])
    interior = ndimage.binary_erosion(m, np.ones((3, 3), bool), border_value=0) & (excess > 0)
    if interior.sum() < MIN_FIT_PIXELS:
        return None, EdgeFit(False, "too few interior pixels")
    res = None
    if eta is None:
        eta, res = fit_emission(excess, polarized, interior)
        if res > MAX_FIT_RESIDUAL or eta in ETA_RANGE:
            return None, EdgeFit(False, "fit not trusted", eta, res)
    dolp = np.where(excess > 0, polarized / np.maximum(excess, 1e-300), 0.0)
    rel = np.maximum(_relative_emissivity(dolp, float(eta)), EMISSIVITY_FLOOR)
    q = excess / rel
    f_near, n_near = _box_mean(q, interior, 9)
    f_local = np.where(n_near >= 2.5, f_near, float(np.median(q[interior])))
    full[box] = np.clip(excess, 0.0, None) / (f_local * rel)
    return full, EdgeFit(True, "", float(eta), res)


def edge_coverage(
    stokes: Any,
    mask: Any,
    object_hotter: bool = True,
    eta: float | None = None,
    background: float | None = None,
) -> np.ndarray | None:
    """Share of each pixel that the object covers, from its thermal emission.

    Against a uniform, unpolarized room a pixel that sees the object over a share c
    reads ``s0 − b = c · F · ε(θ)/ε(0)`` and ``|s1, s2| = c · F · ε(θ)/ε(0) · DoLP(θ)``:
    the ratio of the two is the emission DoLP of the part covered, whatever c is.
    That gives θ, hence the emissivity, hence c. ``F`` (the excess of a fully covered
    pixel facing the camera) and η are fitted to the pixels inside ``mask`` but off
    its edge (:func:`fit_emission`); ``F`` is then averaged locally (the interior
    pixels within 4 px, where there are 3 or more; else the image's), so a
    temperature gradient along the object does not bias the edge. The emissivity is
    read as at least ``EMISSIVITY_FLOOR``.

    Args:
        stokes: ``(H, W, 3)`` linear Stokes image.
        mask: ``(H, W)`` bool first guess of the object (the cut at a level).
        object_hotter: the object is brighter than the room.
        eta: the refractive index; ``None`` fits it.
        background: the room's s0 level; ``None`` takes the median outside ``mask``.

    Returns:
        ``(H, W)`` float coverage estimate (0 in the room, about 1 on the object), or
        ``None`` where the image cannot support it: fewer than ``MIN_FIT_PIXELS``
        interior pixels, or no trusted fit (``MAX_FIT_RESIDUAL``).
    """
    return _edge_coverage(stokes, mask, object_hotter, eta, background)[0]


def thermal_mask(
    s0: Any,
    object_hotter: bool = True,
    level: float | str = DEFAULT_LEVEL,
    radius: int = 0,
    keep: int = 1,
    max_hole: int | None = 2,
    eta: float | None = None,
    return_fit: bool = False,
) -> Any:
    """Boolean object mask of a thermal image: its intensity, or its Stokes image.

    Given the whole linear Stokes image, the pixels along the cut's edge are decided
    again by the share of them the object covers, read from their emission DoLP
    (:func:`edge_coverage`): a pixel is kept where that share is at least
    ``EDGE_COVERAGE``. The cut at ``level`` alone cannot tell a dark pixel at a
    smooth limb (seen at a grazing angle, mostly covered) from a pixel half over the
    room at a sharp edge; the polarization can.

    Args:
        s0: ``(H, W)`` intensity (radiance or counts), or ``(H, W, 3)`` linear Stokes
            ``(s0, s1, s2)`` in the same units; finite.
        object_hotter: the object is brighter than the background (default);
            ``False`` for an object colder than its surroundings.
        level: where to cut between the background's level (0) and the object's
            (1), both found by Otsu's threshold; in (0, 1). ``"otsu"`` cuts at
            Otsu's threshold itself (the behaviour before 0.3 was the default;
            it shrinks the mask at smooth limbs by about a pixel's share).
        radius: radius in pixels of a disk used for opening then closing; 0 (the
            default) skips both, which would delete parts and fill gaps narrower
            than ``2 * radius + 1`` pixels. Use 1–2 only for a speckled image.
        keep: how many of the largest connected components to keep (≥ 1).
        max_hole: fill holes of at most this many pixels (dead pixels); ``None``
            fills every hole (also a mug handle's), 0 none.
        eta: the object's LWIR refractive index for the edge's coverage (Stokes
            input only); ``None`` (the default) fits it to the image
            (:func:`fit_emission`).
        return_fit: also return an :class:`EdgeFit`: whether the edge was decided
            by coverage, and the fitted η.

    Returns:
        ``(H, W)`` bool mask (NumPy, or a torch bool tensor on ``s0``'s device);
        empty where no object stands out of the background (the two levels differ
        by less than ``MIN_SEPARATION`` times the background's spread, as in noise).
        With ``return_fit``, ``(mask, EdgeFit)``.

    Raises:
        InputError: naming the argument for a non-2-D or non-finite image, a
            constant image, or a parameter out of range.
    """
    img = np.asarray(s0.detach().cpu() if is_torch(s0) else s0, dtype=np.float64)
    stokes = None
    if img.ndim == 3 and img.shape[-1] == 3:
        stokes, img = img, img[..., 0]
    if img.ndim != 2:
        raise InputError(
            "s0", f"must be an (H, W) image or (H, W, 3) Stokes image, got shape {img.shape}"
        )
    bad = ~np.isfinite(stokes if stokes is not None else img)
    if bad.any():
        raise InputError("s0", f"has {int(bad.sum())} non-finite value(s)")
    if eta is not None and (
        isinstance(eta, bool) or not isinstance(eta, (int, float)) or not eta > 1
    ):
        raise InputError("eta", f"must be a refractive index > 1, got {eta!r}")
    for name, v, lo in (("keep", keep, 1), ("radius", radius, 0), ("max_hole", max_hole, 0)):
        if name == "max_hole" and v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            none = " or None" if name == "max_hole" else ""
            raise InputError(name, f"must be an integer ≥ {lo}{none}, got {v!r}")
    if level != "otsu" and (
        isinstance(level, (bool, str)) or not isinstance(level, (int, float)) or not 0 < level < 1
    ):
        raise InputError("level", f"must lie in (0, 1) or be 'otsu', got {level!r}")
    b, o, spread, t = _levels(img, object_hotter)
    fit = EdgeFit(False, "s0 only")
    if abs(o - b) < MIN_SEPARATION * spread:
        m = np.zeros(img.shape, bool)  # nothing stands out of the background
        m = _torch_like(m, s0)
        return (m, EdgeFit(False, "nothing stands out")) if return_fit else m
    if level == "otsu":
        m = img > t if object_hotter else img <= t
    else:
        m = (img - b) / (o - b) > level
    if stokes is not None:
        cov, fit = _edge_coverage(stokes, m, object_hotter, eta=eta, background=b)
        if cov is not None:
            edge = _edge(m)
            m = m.copy()
            m[edge] = cov[edge] >= EDGE_COVERAGE
    if radius > 0:
        m = ndimage.binary_opening(m, _disk(radius))
        m = ndimage.binary_closing(m, _disk(radius), border_value=0)
    m = _fill_small_holes(m, max_hole)
    labels, n = ndimage.label(m)
    if n > keep:
        sizes = np.bincount(labels.ravel())[1:]
        largest = np.argsort(sizes)[::-1][:keep] + 1
        m = np.isin(labels, largest)
    m = _torch_like(m, s0)
    return (m, fit) if return_fit else m


def _torch_like(m: np.ndarray, like: Any) -> Any:
    """``m`` as a torch tensor on ``like``'s device if ``like`` is one, else as is."""
    if is_torch(like):
        import torch

        return torch.as_tensor(m, device=like.device)
    return m
