"""Thermal polarization images of a mesh: ray casting, Kirchhoff emission, reflections.

The radiometric model per object pixel (plane-of-incidence frame, first axis = p):

* emission of an opaque body (η real, or complex for a metal) at the local surface
  temperature (``t_object_K``, or :class:`~tpmvs.simulate.temperature.TemperatureField`)
  plus the specular reflection of a uniform blackbody environment at ``t_env_K`` —
  :func:`tpmvs.physics.opaque_body_stokes`;
* one specular bounce that sees something other than the environment: the mirror
  ray of the view ray is cast once; if it hits the object itself (a concavity)
  the incident radiance is what the hit point sends back along it, unpolarized:
  its emission at its own temperature and η, ``ε+(θ') B(T')``, plus its reflection
  of the environment, ``R+(θ') B(t_env_K)`` (θ' the angle at the hit point; a metal
  concavity therefore mirrors the room, not the object's temperature); if it hits a
  :class:`~tpmvs.simulate.config.HotSource` sphere first it is that source's.
  The difference to the environment is reflected with the Fresnel intensity
  coefficients ``(r_s, r_p)`` of unpolarized light — no multiple bounces, no
  diffuse reflection, no polarization of the incident light;
* a rough part keeps only ``1 − d`` of its linear polarization (``depolarization`` d:
  the Mueller matrix ``(1 − d) I + d D(1)``, D the paper's depolarizer);
* rotation into the image frame by the normal's azimuth φ, so emission has AoLP = φ.

Background pixels see the environment directly: unpolarized ``B(t_env_K)``, or a
drawn hot source's ``B(t_K)`` where the pixel's ray meets it before the object
(such pixels are not in the mask).
Temporal noise is Gaussian, the same σ for every pixel of every polarizer image:
``σ = NETD · dB/dT(t_env_K) / sqrt(n_average)`` (a microbolometer's noise does not
depend on the signal; NETD is quoted for a scene at ambient temperature).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from tpmvs import physics, polarimetry
from tpmvs.geometry import Camera, normal_azimuth, pixel_grid, pixel_rays, zenith_angle
from tpmvs.simulate.config import HotSource, SimConfig
from tpmvs.simulate.raycast import Hits, MeshCaster
from tpmvs.simulate.temperature import surface_temperature


@dataclass
class ThermalView:
    """One rendered thermal view.

    Attributes:
        images: ``(H, W, A)`` float32 radiance behind the polarizer at each angle,
            W·m⁻²·sr⁻¹ (band), noise included.
        stokes: ``(H, W, 3)`` float64 noise-free Stokes in the image frame (SPEC §1).
        mask: ``(H, W)`` bool, the object is hit.
        normals: ``(H, W, 3)`` float32 world-frame unit normals, NaN off the object.
    """

    images: np.ndarray
    stokes: np.ndarray
    mask: np.ndarray
    normals: np.ndarray


def noise_sigma(config: SimConfig) -> float:
    """Standard deviation of the temporal noise of one polarizer image, W·m⁻²·sr⁻¹."""
    dbdt = float(physics.band_radiance_dT(config.t_env_K, *config.band_m))
    return config.netd_K * dbdt / np.sqrt(config.n_average)


def reflected_stokes(theta: np.ndarray, eta: complex, radiance: np.ndarray) -> np.ndarray:
    """``(..., 3)`` Stokes, plane-of-incidence frame (p first), of unpolarized
    ``radiance`` ``(...)`` reflected specularly at zenith ``theta`` ``(...)``:
    ``(½(r_s + r_p) L, ½(r_p − r_s) L, 0)`` (s-polarized: s1 ≤ 0)."""
    rs, rp = physics.fresnel_rs(theta, eta), physics.fresnel_rp(theta, eta)
    return np.stack([0.5 * (rs + rp) * radiance, 0.5 * (rp - rs) * radiance, 0 * radiance], -1)


def _sphere_hit_distance(o: np.ndarray, d: np.ndarray, src: HotSource) -> np.ndarray:
    """``(R,)`` distance along unit rays to the sphere ``src`` (inf on a miss)."""
    oc = o - np.asarray(src.center_m)
    b = np.einsum("rc,rc->r", oc, d)
    disc = b**2 - (np.einsum("rc,rc->r", oc, oc) - src.radius_m**2)
    root = np.sqrt(np.maximum(disc, 0.0))
    t = np.where(-b - root > 0, -b - root, -b + root)
    return np.where((disc >= 0) & (t > 0), t, np.inf)


def _seen_object_radiance(seen: Hits, dirs: np.ndarray, config: SimConfig) -> np.ndarray:
    """``(h,)`` unpolarized radiance that the object points ``seen`` (the hits among
    them) send back along the rays ``dirs``: ``ε+ B(T) + R+ B(t_env)`` at their own angle,
    temperature and η (the environment term only with ``reflect_env``)."""
    points, normals, part = seen.points[seen.hit], seen.normals[seen.hit], seen.part[seen.hit]
    theta = np.arccos(np.clip(-np.einsum("rc,rc->r", dirs, normals), 0.0, 1.0))
    own = physics.band_radiance(surface_temperature(points, config), *config.band_m)
    env = physics.band_radiance(config.t_env_K, *config.band_m) if config.reflect_env else 0.0
    out = np.zeros(len(points))
    etas = config.etas
    for p in np.unique(part):
        sel = part == p
        eta = etas[min(int(p), len(etas) - 1)]
        r_plus = 0.5 * (physics.fresnel_rs(theta[sel], eta) + physics.fresnel_rp(theta[sel], eta))
        out[sel] = (1.0 - r_plus) * own[sel] + r_plus * env
    return out


def _incident_excess(
    caster: MeshCaster,
    points: np.ndarray,
    normals: np.ndarray,
    face_normals: np.ndarray,
    dirs: np.ndarray,
    config: SimConfig,
) -> np.ndarray:
    """``(R,)`` radiance arriving along the mirror ray minus what the environment model
    already reflects (``B(t_env)`` or 0 when ``reflect_env`` is off).

    Mirror rays that would enter the flat triangle they leave (grazing rays, where
    the smooth normal and the facet differ) are not cast: they see the environment.
    """
    band = config.band_m
    env = physics.band_radiance(config.t_env_K, *band) if config.reflect_env else 0.0
    excess = np.zeros(len(points))
    if not (config.reflect_self or config.hot_sources):
        return excess
    mirror = dirs - 2 * np.einsum("rc,rc->r", dirs, normals)[:, None] * normals
    scale = np.abs(points).max() + 1e-12
    origins = points + 1e-5 * scale * face_normals
    nearest = np.full(len(points), np.inf)
    if config.reflect_self:
        leaves = np.flatnonzero(np.einsum("rc,rc->r", mirror, face_normals) > 1e-3)
        seen = caster.cast(origins[leaves], mirror[leaves])
        ray = leaves[seen.hit]
        nearest[ray] = np.linalg.norm(seen.points[seen.hit] - origins[ray], axis=1)
        excess[ray] = _seen_object_radiance(seen, mirror[ray], config) - env
    for src in config.hot_sources:
        t = _sphere_hit_distance(origins, mirror, src)
        closer = t < nearest
        excess[closer] = physics.band_radiance(src.t_K, *band) - env
        nearest[closer] = t[closer]
    return excess


def object_stokes(
    caster: MeshCaster, cam: Camera, hits: Hits, dirs: np.ndarray, config: SimConfig
) -> np.ndarray:
    """``(R, 3)`` image-frame Stokes, W·m⁻²·sr⁻¹, of rays ``dirs`` ``(R, 3)`` that all
    hit the object (``hits`` holds their points, normals and parts)."""
    points, normals, part = hits.points, hits.normals, hits.part
    theta = zenith_angle(normals, points, cam.center)
    phi = normal_azimuth(normals @ cam.R.T)
    etas, depol = config.etas, config.depolarizations
    t_local = surface_temperature(points, config)
    excess = _incident_excess(caster, points, normals, hits.face_normals, dirs, config)
    env = physics.band_radiance(config.t_env_K, *config.band_m)
    s = np.zeros((len(points), 3))
    for p in np.unique(part):
        sel = part == p
        eta = etas[min(int(p), len(etas) - 1)]
        th = theta[sel]
        sp = physics.opaque_body_stokes(th, eta, t_local[sel], config.t_env_K, config.band_m)
        sp = np.asarray(sp, dtype=np.float64)
        if not config.reflect_env:
            sp = sp - reflected_stokes(th, eta, np.full(th.shape, env))
        sp = sp + reflected_stokes(th, eta, excess[sel])
        sp[:, 1:] *= 1.0 - depol[min(int(p), len(depol) - 1)]
        s[sel] = sp
    return np.asarray(physics.rotate_stokes(s, phi), dtype=np.float64)


def render_thermal_view(
    caster: MeshCaster, cam: Camera, config: SimConfig, rng: np.random.Generator | None = None
) -> ThermalView:
    """Render one view of the mesh behind ``caster`` with camera ``cam``.

    With ``config.subpixels`` s > 1 each pixel averages the Stokes vectors of s×s rays
    on a regular grid inside it: a silhouette pixel then mixes the object and the room
    as a real lens's blur does. Its mask is set where at least half of its rays hit,
    and its normal is the mean of its rays' normals.

    Args:
        caster: ray caster of the object (world units, metres).
        cam: the thermal camera.
        config: temperatures, η per part, band, polarizer, noise.
        rng: noise generator; None or ``netd_K == 0``: noise-free images.
    """
    h, w = cam.height, cam.width
    uv = pixel_grid(w, h).reshape(-1, 2)
    s = int(config.subpixels)
    if s > 1:
        off = (np.arange(s) + 0.5) / s - 0.5
        du, dv = np.meshgrid(off, off)
        uv = (uv[:, None, :] + np.stack([du.ravel(), dv.ravel()], -1)[None]).reshape(-1, 2)
    stokes, hit, normals = _ray_stokes(caster, cam, config, uv)
    if s > 1:
        stokes = stokes.reshape(h * w, s * s, 3).mean(1)
        covered = hit.reshape(h * w, s * s)
        hit = covered.mean(1) >= 0.5
        n = np.where(covered[..., None], normals.reshape(h * w, s * s, 3), 0.0).sum(1)
        with np.errstate(invalid="ignore", divide="ignore"):
            normals = n / np.linalg.norm(n, axis=1, keepdims=True)
        normals[~hit] = np.nan
    images = polarimetry.polarizer_images_from_stokes(
        stokes, config.angles_rad, extinction_ratio=config.extinction_ratio
    )
    images = np.asarray(images, dtype=np.float64)
    if rng is not None and config.netd_K > 0:
        images = images + rng.normal(0.0, noise_sigma(config), images.shape)
    return ThermalView(
        images=images.reshape(h, w, -1).astype(np.float32),
        stokes=stokes.reshape(h, w, 3),
        mask=hit.reshape(h, w),
        normals=normals.reshape(h, w, 3).astype(np.float32),
    )


def _ray_stokes(
    caster: MeshCaster, cam: Camera, config: SimConfig, uv: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Noise-free image-frame Stokes ``(N, 3)``, object hit ``(N,)`` and world normals
    ``(N, 3)`` (NaN off the object) of the rays through the ``(N, 2)`` pixel coords."""
    origins, dirs = pixel_rays(uv, cam.K, cam.R, cam.t)
    hits = caster.cast(origins, dirs)
    env = physics.band_radiance(config.t_env_K, *config.band_m)
    stokes = np.zeros((len(uv), 3))
    stokes[:, 0] = env
    depth = np.where(hits.hit, np.linalg.norm(hits.points - origins, axis=1), np.inf)
    for src in (s for s in config.hot_sources if s.drawn):
        t = _sphere_hit_distance(origins, dirs, src)
        front = t < depth
        stokes[front, 0] = physics.band_radiance(src.t_K, *config.band_m)
        depth[front] = t[front]
        hits.hit[front] = False
        hits.normals[front] = np.nan
    if hits.hit.any():
        m = hits.hit
        on = Hits(*(getattr(hits, f.name)[m] for f in fields(Hits)))
        stokes[m] = object_stokes(caster, cam, on, dirs[m], config)
    return stokes, hits.hit, hits.normals
