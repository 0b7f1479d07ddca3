"""Cameras of one modality as torch tensors in **normalised** coordinates.

With ``x_world = s x + c`` (an isotropic ``scale_mat``), a world-to-camera pose
``(R, t)`` becomes ``(R, (R c + t) / s)`` on normalised points: projections are
unchanged, directions and normals too, and distances divide by ``s``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from tpmvs.errors import InputError


def split_scale_mat(scale_mat: np.ndarray, name: str = "scale_mat") -> tuple[float, np.ndarray]:
    """``(4, 4)`` ``scale_mat`` -> ``(s, c)`` with ``x_world = s x + c``.

    Raises:
        InputError: unless the matrix is an isotropic positive scale plus translation.
    """
    S = np.asarray(scale_mat, dtype=np.float64)
    if S.shape != (4, 4) or not np.all(np.isfinite(S)):
        raise InputError(name, f"must be a finite (4, 4) matrix, got shape {S.shape}")
    s = S[0, 0]
    if not s > 0 or not np.allclose(S[:3, :3], s * np.eye(3), rtol=1e-6, atol=1e-9 * s):
        raise InputError(name, "must be an isotropic positive scale plus a translation")
    if not np.allclose(S[3], [0, 0, 0, 1]):
        raise InputError(name, "last row must be [0, 0, 0, 1]")
    return float(s), S[:3, 3].copy()


@dataclass
class ViewSet:
    """All views of a modality, batched, in normalised coordinates.

    Attributes:
        K: ``(V, 3, 3)`` intrinsics (pixels).
        K_inv: ``(V, 3, 3)``.
        R: ``(V, 3, 3)`` world-to-camera rotations (same in normalised coords).
        t: ``(V, 3)`` normalised translations, ``x_cam ∝ R x + t``.
        centers: ``(V, 3)`` normalised camera centres ``−Rᵀt``.
        masks: ``(V, H, W)`` bool object masks.
        width: image width ``W``; height: image height ``H``.
        scale: world length of one normalised unit ``s``.
        offset: ``(3,)`` world position of the normalised origin ``c``.
    """

    K: torch.Tensor
    K_inv: torch.Tensor
    R: torch.Tensor
    t: torch.Tensor
    centers: torch.Tensor
    masks: torch.Tensor
    width: int
    height: int
    scale: float
    offset: np.ndarray

    @classmethod
    def from_modality(
        cls, modality, device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32
    ) -> ViewSet:
        """Build from a :class:`tpmvs.data.types.Modality` (cameras, scale_mat, masks)."""
        s, c = split_scale_mat(modality.scale_mat)
        K, R, t = modality.K, modality.R, modality.t
        tn = (np.einsum("vij,j->vi", R, c) + t) / s
        centers = -np.einsum("vji,vj->vi", R, tn)

        def T(a):
            return torch.as_tensor(np.asarray(a), device=device, dtype=dtype)

        masks = torch.as_tensor(np.asarray(modality.masks, dtype=bool), device=device)
        return cls(
            T(K),
            T(np.linalg.inv(K)),
            T(R),
            T(tn),
            T(centers),
            masks,
            modality.width,
            modality.height,
            s,
            c,
        )

    @property
    def n_views(self) -> int:
        return self.K.shape[0]

    def rays(self, view_ids: torch.Tensor, uv: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Normalised rays through pixels (SPEC §1: centre of (u, v) at (u, v)).

        Args:
            view_ids: ``(B,)`` long view indices.
            uv: ``(B, 2)`` pixel coordinates (column, row).

        Returns:
            ``origins`` ``(B, 3)`` (camera centres) and unit ``dirs`` ``(B, 3)``.
        """
        h = torch.cat([uv.to(self.K), torch.ones_like(uv[:, :1], dtype=self.K.dtype)], dim=1)
        cam = torch.einsum("bij,bj->bi", self.K_inv[view_ids], h)
        d = torch.einsum("bji,bj->bi", self.R[view_ids], cam)
        return self.centers[view_ids], torch.nn.functional.normalize(d, dim=1)

    def project(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Project normalised points into every view.

        Args:
            x: ``(M, 3)``.

        Returns:
            ``uv`` ``(M, V, 2)`` pixel coordinates and ``depth`` ``(M, V)``
            (normalised camera-frame z).
        """
        xc = torch.einsum("vij,mj->mvi", self.R, x) + self.t[None]
        h = torch.einsum("vij,mvj->mvi", self.K, xc)
        depth = xc[..., 2]
        uv = h[..., :2] / depth.clamp_min(1e-9)[..., None]
        return uv, depth

    def pixel_index(self, uv: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Nearest pixel of ``uv`` ``(..., 2)``: ``(flat index (...,), inside image (...,))``.

        The flat index is ``v * W + u`` clamped into the image (only meaningful
        where ``inside``).
        """
        px = torch.round(uv).long()
        inside = (px[..., 0] >= 0) & (px[..., 0] < self.width)
        inside &= (px[..., 1] >= 0) & (px[..., 1] < self.height)
        u = px[..., 0].clamp(0, self.width - 1)
        v = px[..., 1].clamp(0, self.height - 1)
        return v * self.width + u, inside

    def bilinear(
        self, maps: torch.Tensor, uv: torch.Tensor, view_ids: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Bilinear interpolation of per-view maps ``(V, H, W, C)`` at ``uv`` ``(M, V, 2)``.

        Pixel centres sit at integer ``(u, v)`` (SPEC §1); coordinates are clamped
        to the image. Returns ``(M, V, C)``. With ``view_ids`` ``(K,)``, ``uv`` is
        ``(M, K, 2)`` in those views only, and the result ``(M, K, C)``.
        """
        V, H, W = self.n_views, self.height, self.width
        u = uv[..., 0].clamp(0, W - 1)
        v = uv[..., 1].clamp(0, H - 1)
        u0 = u.floor().long().clamp(max=W - 2) if W > 1 else u.long() * 0
        v0 = v.floor().long().clamp(max=H - 2) if H > 1 else v.long() * 0
        fu, fv = (u - u0)[..., None], (v - v0)[..., None]
        m = maps.reshape(V, H * W, -1)
        ids = torch.arange(V, device=uv.device) if view_ids is None else view_ids
        vid = ids.expand_as(u0)
        u1, v1 = (u0 + 1).clamp(max=W - 1), (v0 + 1).clamp(max=H - 1)

        def at(vv, uu):
            return m[vid, vv * W + uu]

        top = at(v0, u0) * (1 - fu) + at(v0, u1) * fu
        bottom = at(v1, u0) * (1 - fu) + at(v1, u1) * fu
        return top * (1 - fv) + bottom * fv

    def lookup(self, maps: torch.Tensor, flat: torch.Tensor) -> torch.Tensor:
        """Values of per-view maps ``(V, H, W, ...)`` at flat pixel indices ``(M, V)``."""
        V = self.n_views
        m = maps.reshape(V, self.height * self.width, *maps.shape[3:])
        vid = torch.arange(V, device=flat.device).expand_as(flat)
        return m[vid, flat]


def sphere_footprint(views: ViewSet) -> torch.Tensor:
    """``(V, H, W)`` bool: pixels whose rays meet the unit sphere."""
    from tpmvs.render.tracing import sphere_chord

    H, W = views.height, views.width
    v, u = torch.meshgrid(
        torch.arange(H, device=views.K.device),
        torch.arange(W, device=views.K.device),
        indexing="ij",
    )
    uv = torch.stack([u, v], -1).reshape(-1, 2).to(views.K)
    out = []
    for i in range(views.n_views):
        o, d = views.rays(torch.full((H * W,), i, device=uv.device), uv)
        out.append(sphere_chord(o, d)[2].reshape(H, W))
    return torch.stack(out)


def mask_band(views: ViewSet, band_px: int) -> torch.Tensor:
    """``(V, H, W)`` bool: the masks grown by ``band_px`` pixels (city-block distance).

    MVAS draws its training pixels from this domain: the object plus a ring
    of background wide enough for the silhouette term to carve the hull.
    """
    if band_px < 0:
        from tpmvs.errors import InputError

        raise InputError("band_px", f"must be >= 0, got {band_px}")
    m = views.masks.to(torch.float32)[:, None]
    kernel = torch.tensor([[0.0, 1.0, 0.0], [1.0, 1.0, 1.0], [0.0, 1.0, 0.0]], device=m.device)
    for _ in range(int(band_px)):
        m = (torch.nn.functional.conv2d(m, kernel[None, None], padding=1) > 0).to(m.dtype)
    return m[:, 0].bool()
