"""Which observations are emission-dominated (AoLP = φ) and which reflection-dominated
(AoLP = φ + π/2), decided from the images alone (docs/reconstruction.md, "Phase").

An opaque body at temperature T that reflects the radiance ``L_in`` arriving along
its mirror ray sends ``s0 = ε B(T) + (1 − ε) L_in`` and a linear polarization
``∝ (ε_p − ε_s)(B(T) − L_in)`` along the plane of incidence
(``tpmvs.physics.phase``): where the object outshines what it reflects the AoLP is
the normal's azimuth φ, where the reflection wins it is φ + π/2, and at
``B(T) = L_in`` the polarization vanishes.

Where the object reflects the uniform room, ``L_in`` is the radiance ``L_bg`` of
the background pixels, and ``s0 − L_bg = ε (B(T) − L_bg)`` has the sign of the
phase, whatever the object's (possibly non-uniform) temperature. That is the
``pixel`` rule. A hot neighbour or a lamp seen along the mirror ray raises
``L_in`` locally and can flip the phase where ``s0`` alone cannot tell; the
``latent`` rule starts from the ``pixel`` prior and lets each observation take
the other phase when the current normal fits it better by ``margin``
(:func:`latent_tsc_loss`), so that the other views of the point decide.

Modes (``TrainConfig.phase``):

* ``emission``: AoLP = φ everywhere (the paper's assumption);
* ``scene``: one phase for the whole scene, from the sign of the median object
  contrast ``s0 − L_bg`` (a cold object: all φ + π/2);
* ``pixel``: per pixel, from the sign of ``s0 − L_bg``;
* ``latent``: ``pixel`` as a prior, then per observation (point × view) the phase
  the current normal agrees with (:func:`latent_tsc_loss`).

:func:`phase_report` also measures how much of the object carries an informative
AoLP and writes the warning for an object at almost the temperature of the room.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from tpmvs.errors import InputError
from tpmvs.recon.losses import projected_tangents, weighted_view_mean

PHASE_MODES = ("emission", "scene", "pixel", "latent")
INFORMATIVE_WEIGHT = 0.5
"""A pixel's AoLP is informative where its reliability weight is at least this."""
MIN_INFORMATIVE_SHARE = 0.6
"""Warn when fewer of the object's pixels than this carry an informative AoLP."""
HIGH_CONTRAST_SIGMA = 200.0
"""Above this object-to-room contrast (in s0 noise std) a lack of usable AoLP is not
the temperature's fault: the warning then names the DoLP and the noise instead.
Emission is polarized by a few per cent, so the AoLP needs a contrast far above the
noise: on the test sphere (NETD 40 mK) 1 K gives 25 std and 28 % usable pixels,
3 K 75 std and 60 %, 22 K 595 std and 95 %."""


def check_mode(mode: str) -> str:
    """``mode`` if it is one of :data:`PHASE_MODES`, else :class:`InputError`."""
    if mode not in PHASE_MODES:
        raise InputError("phase", f"use one of {', '.join(PHASE_MODES)}, got {mode!r}")
    return mode


def background_radiance(s0: np.ndarray, masks: np.ndarray) -> float | None:
    """Median ``s0`` of the pixels outside the masks (None when there are none).

    The median ignores the few background pixels where a hot source is drawn.
    """
    bg = np.asarray(s0)[~np.asarray(masks, dtype=bool)]
    bg = bg[np.isfinite(bg)]
    return float(np.median(bg)) if bg.size else None


def phase_signs(stokes: np.ndarray, masks: np.ndarray, mode: str) -> np.ndarray:
    """``(V, H, W)`` float32 phase prior: +1 emission-dominated, −1 reflection-dominated
    (background pixels keep +1: their AoLP is not used).

    Args:
        stokes: ``(V, H, W, 3)`` measured Stokes (only ``s0`` is read).
        masks: ``(V, H, W)`` bool object masks.
        mode: one of :data:`PHASE_MODES` (``latent`` gives its ``pixel`` prior).

    Raises:
        InputError: the images hold no background pixel to compare with (modes
            other than ``emission``).
    """
    check_mode(mode)
    masks = np.asarray(masks, dtype=bool)
    signs = np.ones(masks.shape, dtype=np.float32)
    if mode == "emission":
        return signs
    s0 = np.asarray(stokes)[..., 0]
    l_bg = background_radiance(s0, masks)
    if l_bg is None:
        raise InputError(
            "phase", "the masks cover every pixel: no background to compare the object with"
        )
    contrast = np.nan_to_num(s0 - l_bg)
    if mode == "scene":
        obj = contrast[masks]
        if obj.size and np.median(obj) < 0:
            signs[masks] = -1
        return signs
    signs[masks & (contrast < 0)] = -1
    return signs


def flip_aolp(aolp: np.ndarray | torch.Tensor, signs):
    """AoLP turned by π/2 where ``signs < 0`` (the normal's azimuth there), in [0, π)."""
    if isinstance(aolp, torch.Tensor):
        return (aolp + (signs < 0).to(aolp.dtype) * (torch.pi / 2)) % torch.pi
    return (aolp + (np.asarray(signs) < 0) * (np.pi / 2)) % np.pi


def phase_residuals(
    normals: torch.Tensor, aolp: torch.Tensor, R: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(P, V)`` TSC residuals ``(nᵀt(φ))²`` and ``(nᵀt(φ + π/2))²`` of both phases."""
    t0 = projected_tangents(aolp, R).to(normals.dtype)
    t1 = projected_tangents(aolp + torch.pi / 2, R).to(normals.dtype)
    e0 = torch.einsum("pc,pvc->pv", normals, t0) ** 2
    e1 = torch.einsum("pc,pvc->pv", normals, t1) ** 2
    return e0, e1


def latent_choice(
    normals: torch.Tensor, aolp: torch.Tensor, R: torch.Tensor, margin: float = 0.05
) -> torch.Tensor:
    """``(P, V)`` bool: the observation takes the other phase (AoLP + π/2) under
    :func:`latent_tsc_loss`'s rule, for normals ``(P, 3)`` and prior AoLP ``(P, V)``."""
    e0, e1 = phase_residuals(normals, aolp, R)
    return e1 + margin < e0


def latent_tsc_loss(
    normals: torch.Tensor,
    aolp: torch.Tensor,
    R: torch.Tensor,
    vis: torch.Tensor,
    weights: torch.Tensor | None = None,
    margin: float = 0.05,
) -> tuple[torch.Tensor, torch.Tensor]:
    """TSC whose per-view residual may take the other phase.

    ``eᵢ = (nᵀtᵢ(φᵢ))²`` for the prior AoLP ``φᵢ``, replaced by
    ``(nᵀtᵢ(φᵢ + π/2))² + margin`` where that is smaller: an observation leaves its
    prior only where the current normal clearly disagrees with it (by more than
    ``margin`` in squared sine). The loss is ``Σᵢ Φᵢwᵢeᵢ / Σᵢ Φᵢwᵢ`` averaged over
    points, as :func:`tpmvs.recon.losses.tsc_loss`.

    Args:
        normals: ``(P, 3)`` unit normals.
        aolp: ``(P, V)`` prior AoLP (after :func:`flip_aolp`), radians.
        R: ``(V, 3, 3)`` world-to-camera rotations.
        vis: ``(P, V)`` bool visibility.
        weights: ``(P, V)`` optional non-negative weights.
        margin: how much better the other phase must fit, ≥ 0 (∞: the prior only).

    Returns:
        The scalar loss and the share of visible, weighted observations that took
        the other phase (a float tensor, for logging).
    """
    e0, e1 = phase_residuals(normals, aolp, R)
    e1 = e1 + margin
    other = e1 < e0
    w = vis.to(normals.dtype)
    if weights is not None:
        w = w * weights.to(normals.dtype)
    share = (w * other).sum() / w.sum().clamp_min(1e-12)
    return weighted_view_mean(torch.where(other, e1, e0), vis, weights), share.detach()


def phase_report(
    stokes: np.ndarray, masks: np.ndarray, weights: np.ndarray | None, noise_s0: float | None
) -> dict:
    """What the images say about the phase and the contrast with the room.

    Args:
        stokes: ``(V, H, W, 3)`` measured Stokes.
        masks: ``(V, H, W)`` bool.
        weights: ``(V, H, W)`` AoLP reliability in [0, 1]
            (``tpmvs.recon.reliability``), or None when the noise is unknown.
        noise_s0: noise std of ``s0`` (None: unknown).

    Returns:
        A JSON-able dict: ``background_s0``, ``contrast_median`` (object ``s0 −
        L_bg``, image units) and ``contrast_sigma`` (the same in noise std),
        ``cold_share`` (object pixels darker than the background),
        ``informative_share`` (object pixels of reliability ≥ 0.5, None without
        weights) and ``warning`` (a sentence, or None).
    """
    masks = np.asarray(masks, dtype=bool)
    s0 = np.asarray(stokes)[..., 0]
    l_bg = background_radiance(s0, masks)
    out: dict = {
        "background_s0": l_bg,
        "contrast_median": None,
        "contrast_sigma": None,
        "cold_share": None,
        "informative_share": None,
        "warning": None,
    }
    if l_bg is None or not masks.any():
        return out
    contrast = np.nan_to_num(s0[masks] - l_bg)
    med = float(np.median(contrast))
    out["contrast_median"] = med
    if noise_s0 and noise_s0 > 0:
        out["contrast_sigma"] = med / noise_s0
    out["cold_share"] = float((contrast < 0).mean())
    out["contrast_sigma"] = _finite(out["contrast_sigma"])
    if weights is not None:
        w = np.nan_to_num(np.asarray(weights)[masks])
        share = float((w >= INFORMATIVE_WEIGHT).mean())
        out["informative_share"] = share
        if share < MIN_INFORMATIVE_SHARE:
            sig = out["contrast_sigma"]
            how = "" if sig is None else f" (its s0 is {abs(sig):.0f} noise std from the room's)"
            if sig is not None and abs(sig) >= HIGH_CONTRAST_SIGMA:
                out["warning"] = (
                    f"warning: only {100 * share:.0f}% of the object's pixels carry a usable "
                    f"AoLP although the object stands well apart from the room{how}: its degree "
                    "of linear polarization is too low against the noise of the Stokes images "
                    "(a metal, a rough or depolarizing surface, or a noise estimate that is too "
                    "high, e.g. from unregistered or mosaic images). Average more frames or check "
                    "the polarizer images; the shape of this run rests mostly on the silhouettes."
                )
                return out
            out["warning"] = (
                f"warning: only {100 * share:.0f}% of the object's pixels carry a usable AoLP: "
                f"the object is at almost the temperature of its surroundings{how}, and "
                "where emission and reflection cancel the AoLP says nothing about the shape. "
                "Warm or cool the object by several kelvin (or average more frames) and capture "
                "again; the shape of this run rests mostly on the silhouettes."
            )
    return out


def cold_warning(report: dict, mode: str) -> str | None:
    """A warning for a mostly cold object fitted with ``phase=emission``."""
    cold = report.get("cold_share")
    if mode != "emission" or cold is None or cold <= 0.5:
        return None
    return (
        f"warning: {100 * cold:.0f}% of the object is darker than the background (colder than "
        "the room): its AoLP is the normal's azimuth + 90 deg, which phase=emission does not "
        "expect; use --set phase=pixel (or latent) for such objects (docs/reconstruction.md)"
    )


def _finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else x
