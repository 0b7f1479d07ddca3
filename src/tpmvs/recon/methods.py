"""Method plug-ins: the data term of the loss.

The trainer owns ray tracing, the silhouette and Eikonal terms and the
schedules for every method; a :class:`Method` adds its data term. Register a
new one with :func:`register_method`; :func:`make_method` imports
``tpmvs.baselines`` lazily so that the baselines can register ``mvas`` and ``idr``.

What a method receives each iteration:

* :class:`PixelBatch` ``batch`` — the sampled pixels (B of them): ``view_ids``
  ``(B,)`` long, ``uv`` ``(B, 2)`` pixel coords (column, row), ``flat`` ``(B,)``
  long index ``v·W + u`` into that view, ``origins``/``dirs`` ``(B, 3)``
  normalised rays, ``mask`` ``(B,)`` bool.
* :class:`Surface` ``surface`` — for the ``M`` batch pixels whose ray hits the
  field inside the mask: ``sel`` ``(M,)`` their indices into the batch,
  ``points`` ``(M, 3)`` surface points differentiable in θ (IDR formula),
  ``gradients`` ``(M, 3)`` ``∇ₓf`` at them (differentiable), ``normals``
  ``(M, 3)`` unit ``∇f/‖∇f‖``, ``features`` ``(M, F)`` field features
  (``F = field.feature_dim``), and, when the method sets
  ``needs_visibility``, ``projection`` (nearest pixel of every point in every
  view, :class:`tpmvs.render.Projection`) and ``vis`` ``(M, V)`` bool.
  Also ``hit`` ``(B,)`` bool (network hit, any mask) and ``f_star`` ``(B,)``
  (min SDF along the ray, differentiable, valid where ``~(hit & mask)``).
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from tpmvs.errors import InputError
from tpmvs.recon.losses import (
    dolp_loss,
    point_view_means,
    projected_tangents,
    tsc_loss,
    tsc_residuals,
)
from tpmvs.render.views import ViewSet


@dataclass
class PixelBatch:
    """Sampled pixels of one iteration (see the module docstring)."""

    view_ids: torch.Tensor
    uv: torch.Tensor
    flat: torch.Tensor
    origins: torch.Tensor
    dirs: torch.Tensor
    mask: torch.Tensor


@dataclass
class Surface:
    """Surface quantities of one iteration (see the module docstring)."""

    sel: torch.Tensor
    points: torch.Tensor
    gradients: torch.Tensor
    normals: torch.Tensor
    features: torch.Tensor
    hit: torch.Tensor
    f_star: torch.Tensor
    projection: object | None = None
    vis: torch.Tensor | None = None


class Method:
    """Base class of a data term.

    Attributes:
        name: registry key.
        needs_visibility: the trainer fills ``surface.projection`` and ``surface.vis``.
        feature_dim: field features the method needs (the trainer sizes the field).
    """

    name = "base"
    needs_visibility = False
    feature_dim = 0

    def prepare(self, modality, views: ViewSet, config) -> None:
        """Move the observations it needs to ``views``' device (called once).

        Args:
            modality: :class:`tpmvs.data.types.Modality` being fitted.
            views: its cameras and masks as tensors (normalised coordinates).
            config: the :class:`tpmvs.recon.config.TrainConfig`.
        """
        self.views = views

    def extra_modules(self) -> dict[str, nn.Module]:
        """Trainable networks besides the field (optimised and checkpointed too)."""
        return {}

    def loss(self, batch: PixelBatch, surface: Surface) -> dict[str, torch.Tensor]:
        """Weighted data terms; the trainer adds them to the total loss."""
        raise NotImplementedError


class TSCMethod(Method):
    """The paper's data term: TSC on the thermal AoLP (AoLP = φ, no ambiguity).

    With ``config.phase`` other than ``emission`` the AoLP is turned by π/2 where
    the observation is reflection-dominated (``tpmvs.recon.phase``); ``report``
    holds what the images say about the phase and the contrast with the room.
    """

    name = "tpmvs"
    needs_visibility = True

    def prepare(self, modality, views: ViewSet, config) -> None:
        from tpmvs.recon import phase as ph

        super().prepare(modality, views, config)
        if modality.aolp is None:
            raise InputError("modality", f"{modality.name!r} has no AoLP maps")
        self.phase_mode = ph.check_mode(config.phase)
        self.phase_margin = float(config.phase_margin)
        self.phase_latent_start = float(config.phase_latent_start)
        self.progress, self.flip_share = 0.0, None
        if not self.phase_margin >= 0:
            raise InputError("phase_margin", f"must be >= 0, got {config.phase_margin!r}")
        if not 0 <= self.phase_latent_start <= 1:
            raise InputError(
                "phase_latent_start", f"must be in [0, 1], got {config.phase_latent_start!r}"
            )
        if self.phase_mode != "emission" and modality.stokes is None:
            raise InputError(
                "phase", f"phase={self.phase_mode!r} needs Stokes images; use phase=emission"
            )
        aolp = modality.aolp
        if self.phase_mode != "emission":
            signs = ph.phase_signs(modality.stokes, modality.masks, self.phase_mode)
            aolp = ph.flip_aolp(aolp, signs)
        self.aolp = torch.as_tensor(aolp, device=views.K.device, dtype=views.K.dtype)
        m = views.masks.to(self.aolp.dtype)
        # AoLP is an axis (mod π): interpolate the doubled-angle vector, in-mask only
        self.doubled = torch.stack(
            [m * torch.cos(2 * self.aolp), m * torch.sin(2 * self.aolp), m], -1
        )
        self.weights = None
        if config.tsc_weighting == "reliability":
            self.weights = reliability_maps(
                modality, views, config.reliability_noise, config.mosaic_ifov
            )
        elif config.tsc_weighting != "none":
            raise InputError(
                "tsc_weighting", f"use 'none' or 'reliability', got {config.tsc_weighting!r}"
            )
        self.report = self._phase_report(modality, views, config)
        self._prepare_dolp(modality, views, config)

    def _prepare_dolp(self, modality, views: ViewSet, config) -> None:
        """Maps of the zenith term (``config.lambda_dolp``): the emitted DoLP and its
        weights, or None with the reason in ``report["dolp_warning"]``."""
        self.lambda_dolp = float(config.lambda_dolp)
        self.dolp, self.dolp_gain = None, None
        if not self.lambda_dolp >= 0:
            raise InputError("lambda_dolp", f"must be >= 0, got {config.lambda_dolp!r}")
        if self.lambda_dolp == 0:
            return
        self.dolp_eta = float(config.dolp_eta)
        if not self.dolp_eta > 1:
            raise InputError("dolp_eta", f"must be > 1, got {config.dolp_eta!r}")
        if config.dolp_gain not in ("fit", "fixed"):
            raise InputError("dolp_gain", f"use 'fit' or 'fixed', got {config.dolp_gain!r}")
        self.fit_gain = config.dolp_gain == "fit"
        self.dolp_views = config.dolp_views
        if self.dolp_views not in ("source", "all"):
            raise InputError("dolp_views", f"use 'source' or 'all', got {config.dolp_views!r}")
        self.dolp_max_zenith = math.radians(float(config.dolp_max_zenith_deg))
        if not 0 < self.dolp_max_zenith <= math.pi / 2:
            raise InputError(
                "dolp_max_zenith_deg",
                f"must be in (0, 90], got {config.dolp_max_zenith_deg!r}",
            )
        if self.name != "tpmvs" or modality.name != "thermal" or modality.stokes is None:
            why = (
                f"method 'tpmvs', not {self.name!r}" if self.name != "tpmvs"
                else "Stokes images" if modality.stokes is None else "thermal images"
            )  # fmt: skip
            msg = f"lambda_dolp skipped: the zenith term needs {why} (the emitted DoLP)"
            self.report = {**(self.report or {}), "dolp_warning": msg}
            return
        from tpmvs.recon.polsweep import emission_dolp

        dolp, b_env = emission_dolp(modality.stokes, modality.masks)
        top = (self.dolp_eta**2 - 1) / (self.dolp_eta**2 + 1)  # the DoLP at grazing view
        dolp = np.clip(dolp, 0.0, top)
        # the emitted DoLP's noise grows as 1 / contrast: pixels with less contrast
        # than the object's median count as its square
        contrast = np.abs(np.asarray(modality.stokes[..., 0], dtype=np.float64) - b_env)
        masks = np.asarray(modality.masks, dtype=bool)
        ref = float(np.median(contrast[masks])) if masks.any() else 0.0
        w = np.clip(contrast / ref, 0.0, 1.0) ** 2 if ref > 0 else np.zeros_like(contrast)
        t = lambda a: torch.as_tensor(a, device=views.K.device, dtype=views.K.dtype)  # noqa: E731
        m = views.masks.to(views.K.dtype)
        self.dolp = torch.stack([m * t(dolp), m], -1)  # bilinear over in-mask pixels
        self.dolp_weights = t(w) * m

    def _phase_report(self, modality, views: ViewSet, config) -> dict | None:
        """:func:`tpmvs.recon.phase.phase_report` of a thermal modality with Stokes images,
        plus the warning for a cold object fitted with ``phase=emission``."""
        from tpmvs.recon import phase as ph

        if modality.name != "thermal" or modality.stokes is None:
            return None
        weights, noise_s0 = self.weights, None
        if modality.images is not None and modality.angles_rad is not None:
            try:
                noise_s0 = stokes_noise(modality)[0]
            except InputError:  # fewer than 4 angles, empty masks: no noise estimate
                noise_s0 = None
        if weights is None:
            try:
                weights = reliability_maps(
                    modality, views, config.reliability_noise, config.mosaic_ifov
                )
            except InputError:
                weights = None
        w = None if weights is None else weights.detach().cpu().numpy()
        report = ph.phase_report(modality.stokes, modality.masks, w, noise_s0)
        report["phase"] = self.phase_mode
        report["cold_warning"] = ph.cold_warning(report, self.phase_mode)
        return report

    def set_progress(self, fraction: float) -> None:
        """Share of the training done (the trainer calls it every step)."""
        self.progress = float(fraction)

    def observed_aolp(self, surface: Surface) -> torch.Tensor:
        """``(M, V)`` AoLP at the projection of every surface point in every view.

        Bilinear in the doubled angle over the in-mask neighbours (nearest pixel
        if the projection carries no sub-pixel ``uv``).
        """
        return self._aolp_at(surface.projection)

    def _aolp_at(self, proj) -> torch.Tensor:
        """:meth:`observed_aolp` at a :class:`tpmvs.render.visibility.Projection`."""
        if proj.uv is None:
            return self.views.lookup(self.aolp, proj.flat)
        c = self.views.bilinear(self.doubled, proj.uv.to(self.doubled.dtype))
        return (0.5 * torch.atan2(c[..., 1], c[..., 0])) % torch.pi

    def loss(self, batch: PixelBatch, surface: Surface) -> dict[str, torch.Tensor]:
        phi = self.observed_aolp(surface)
        w = None
        if self.weights is not None:
            w = self.views.lookup(self.weights, surface.projection.flat)
        if self.phase_mode == "latent" and self.progress >= self.phase_latent_start:
            from tpmvs.recon.phase import latent_tsc_loss

            tsc, share = latent_tsc_loss(
                surface.normals, phi, self.views.R, surface.vis, w, self.phase_margin
            )
            self.flip_share = float(share)
            out = {"tsc": tsc}
        else:
            tangents = projected_tangents(phi, self.views.R)
            out = {"tsc": tsc_loss(surface.normals, tangents, surface.vis, w)}
        if self.dolp is not None:
            out["dolp"] = self.lambda_dolp * self._dolp_term(surface, batch)
        return out

    @torch.no_grad()
    def point_residuals(self, normals: torch.Tensor, projection, vis: torch.Tensor) -> torch.Tensor:
        """``(M,)`` the TSC residual ``Σᵢ Φᵢwᵢ(nᵀtᵢ)² / Σᵢ Φᵢwᵢ`` of each point, with this
        data term's AoLP and weights (0 where no view sees it); what
        ``residual_fraction`` samples by (:mod:`tpmvs.recon.focus`)."""
        t = projected_tangents(self._aolp_at(projection), self.views.R)
        w = None if self.weights is None else self.views.lookup(self.weights, projection.flat)
        return point_view_means(tsc_residuals(normals, t), vis, w)[0]

    def _dolp_term(self, surface: Surface, batch: PixelBatch | None = None) -> torch.Tensor:
        """The zenith term (unweighted) at the batch's surface points; ``dolp_views``
        ``source`` reads each point's own pixel of ``batch``."""
        if self.dolp_views == "source" and batch is not None:
            sel = surface.sel
            vid, flat = batch.view_ids[sel], batch.flat[sel]
            c = self.dolp.reshape(self.views.n_views, -1, 2)[vid, flat]
            observed = (c[:, 0] / c[:, 1].clamp_min(1e-12))[:, None]
            w = self.dolp_weights.reshape(self.views.n_views, -1)[vid, flat][:, None]
            to_cam = -batch.dirs[sel][:, None]
            seen = torch.ones_like(observed, dtype=torch.bool)
            loss, self.dolp_gain = dolp_loss(
                surface.normals, to_cam, observed, seen, self.dolp_eta, w, self.fit_gain,
                self.dolp_max_zenith,
            )  # fmt: skip
            return loss
        proj = surface.projection
        if proj.uv is None:  # nearest pixel
            c = self.views.lookup(self.dolp, proj.flat)
        else:
            c = self.views.bilinear(self.dolp, proj.uv.to(self.dolp.dtype))
        observed = c[..., 0] / c[..., 1].clamp_min(1e-12)
        w = self.views.lookup(self.dolp_weights, proj.flat)
        to_cam = torch.nn.functional.normalize(
            self.views.centers[None] - surface.points.detach()[:, None], dim=-1
        )
        loss, self.dolp_gain = dolp_loss(
            surface.normals, to_cam, observed, surface.vis, self.dolp_eta, w, self.fit_gain,
            self.dolp_max_zenith,
        )  # fmt: skip
        return loss


MOSAIC_BACKGROUND_GAP_PX = 4
"""Background pixels this far from every object pixel measure a mosaic sensor's noise."""


def image_noise(modality) -> float:
    """Per-image noise std of the modality's polarizer images, from the misfit of the
    Stokes model (:func:`tpmvs.recon.reliability.estimate_image_noise`).

    On the object of a rotating-polarizer capture the misfit is noise only. The four
    sub-pixels of a mosaic (division-of-focal-plane) sensor see four different points,
    so there the object's misfit also holds that instantaneous-field-of-view error,
    about 10× the noise on a 45 °C object (benchmarks/results/mosaic.md); a scene whose
    entry has a ``mosaic`` record takes the noise from the background pixels at least
    :data:`MOSAIC_BACKGROUND_GAP_PX` away from the object, by the robust (median)
    estimate, when 1000 or more of them exist.
    """
    from scipy.ndimage import binary_dilation

    from tpmvs.recon import reliability as rel

    images, angles, masks = modality.images, modality.angles_rad, modality.masks
    if (modality.meta or {}).get("mosaic"):
        grow = np.ones((1, 2 * MOSAIC_BACKGROUND_GAP_PX + 1, 2 * MOSAIC_BACKGROUND_GAP_PX + 1))
        far = ~binary_dilation(np.asarray(masks, dtype=bool), structure=grow.astype(bool))
        if far.sum() >= 1000:
            return rel.estimate_image_noise(images, angles, far, robust=True)
    return rel.estimate_image_noise(images, angles, masks)


def stokes_noise(modality) -> tuple[float, float]:
    """Noise std of ``s0`` and of ``s1``/``s2`` of the modality's Stokes images, from
    :func:`image_noise` through the Stokes fit
    (:func:`tpmvs.recon.reliability.stokes_noise_std`).

    A mosaic demosaiced ``centred`` interpolates each angle (its noise falls to
    :data:`~tpmvs.polarimetry.mosaic.CENTRED_NOISE_SHARE` of the raw pixels', which
    is what the misfit measures) but keeps each block's own ``s0``, whose noise is
    the raw pixels'.
    """
    from tpmvs.recon import reliability as rel

    s0, s12 = rel.stokes_noise_std(image_noise(modality), modality.angles_rad)
    if ((modality.meta or {}).get("mosaic") or {}).get("demosaic") == "centred":
        from tpmvs.polarimetry.mosaic import CENTRED_NOISE_SHARE

        s0 /= CENTRED_NOISE_SHARE
    return s0, s12


def reliability_maps(
    modality, views: ViewSet, noise: float | None, mosaic_ifov: float = 0.0
) -> torch.Tensor:
    """``(V, H, W)`` TSC weights from ``tpmvs.recon.reliability.aolp_reliability``.

    ``noise`` is the std of ``s1``/``s2``; None estimates it from the misfit of
    the Stokes model of the polarizer images (needs 4 or more angles). For a scene
    whose entry has a ``mosaic`` record, a ``mosaic_ifov`` > 0 multiplies the weights
    by :func:`tpmvs.recon.reliability.ifov_factor` (``TrainConfig.mosaic_ifov``).
    """
    from tpmvs.recon import reliability as rel

    if not (np.isfinite(mosaic_ifov) and mosaic_ifov >= 0):
        raise InputError("mosaic_ifov", f"must be 0 (off) or positive, got {mosaic_ifov!r}")
    if modality.stokes is None:
        raise InputError("tsc_weighting", "'reliability' needs Stokes images in the scene")
    if noise is None:
        if modality.images is None or modality.angles_rad is None or len(modality.angles_rad) < 4:
            raise InputError(
                "reliability_noise",
                "give it: the scene has no images at 4+ "
                "polarizer angles to estimate the noise from",
            )
        noise = stokes_noise(modality)[1]
    st = torch.as_tensor(modality.stokes, device=views.K.device, dtype=views.K.dtype)
    weights = rel.aolp_reliability(st, float(noise)).to(views.K.dtype)
    if mosaic_ifov and (modality.meta or {}).get("mosaic"):
        weights = weights * rel.ifov_factor(st, float(mosaic_ifov)).to(weights.dtype)
    return weights


METHODS: dict[str, type[Method]] = {"tpmvs": TSCMethod}
"""Registry of data terms by name."""


def register_method(name: str, cls: type[Method]) -> None:
    """Add (or replace) a method under ``name``."""
    METHODS[name] = cls


def make_method(name: str) -> Method:
    """Instantiate the method ``name``, importing ``tpmvs.baselines`` if needed.

    Raises:
        InputError: for a name nothing registers.
    """
    if name not in METHODS:
        try:
            importlib.import_module("tpmvs.baselines")
        except ModuleNotFoundError:
            pass
    if name not in METHODS:
        raise InputError("method", f"unknown method {name!r}; known: {sorted(METHODS)}")
    return METHODS[name]()
