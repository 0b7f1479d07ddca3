"""Typed configuration of a simulated capture (sensor, temperatures, materials, noise).

The resolved config is stored in ``scene.json`` under ``"simulation"`` by
:func:`tpmvs.simulate.simulate_scene`, so a scene says how it was made.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from tpmvs.errors import InputError
from tpmvs.simulate.temperature import TemperatureField

ALUMINIUM_ETA = complex(31.3, 104.1)
"""Complex refractive index ``n + iκ`` of aluminium at 10 µm: the Drude fit of Ordal et
al., Appl. Opt. 22, 1099 (1983) (ω_p = 1.19e5 cm⁻¹, ω_τ = 660 cm⁻¹). Over 8–14 µm it runs
from 21.5 + 86.9i to 52.0 + 133.0i, yet the normal emissivity stays 0.0107–0.0102
(docs/conventions.md §16)."""

NAMED_ETAS = {"aluminium": ALUMINIUM_ETA, "aluminum": ALUMINIUM_ETA}
"""Materials that ``--eta`` accepts by name."""


@dataclass(frozen=True)
class Sensor:
    """A pinhole thermal camera; the default is a FLIR Boson 320 with a 15 mm lens."""

    width: int = 320
    """Image width in pixels."""
    height: int = 256
    """Image height in pixels."""
    pitch_um: float = 12.0
    """Pixel pitch in micrometres."""
    focal_mm: float = 15.0
    """Lens focal length in millimetres."""

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            if not getattr(self, name) >= 1:
                raise InputError(f"sensor.{name}", f"must be >= 1 pixel, got {getattr(self, name)}")
        for name in ("pitch_um", "focal_mm"):
            if not getattr(self, name) > 0:
                raise InputError(f"sensor.{name}", f"must be > 0, got {getattr(self, name)}")

    @property
    def f_px(self) -> float:
        """Focal length in pixels (1250 for the Boson 320 with 15 mm)."""
        return self.focal_mm * 1e3 / self.pitch_um

    @property
    def K(self) -> np.ndarray:
        """``(3, 3)`` intrinsics with the principal point at the image centre."""
        return np.array(
            [[self.f_px, 0, (self.width - 1) / 2], [0, self.f_px, (self.height - 1) / 2], [0, 0, 1]]
        )


@dataclass(frozen=True)
class HotSource:
    """A hot sphere (a lamp, a radiator, a warm mug beside the object): a blackbody that
    the object reflects specularly and that the camera sees where it is in view."""

    center_m: tuple[float, float, float]
    """Centre, metres, z up, the object standing on z = 0: in world coordinates, or for
    ``with_camera`` sources where it is at the first view (first camera on the +y side)."""
    radius_m: float
    """Radius in metres."""
    t_K: float
    """Blackbody temperature in kelvin."""
    drawn: bool = True
    """Also draw it in the images (unpolarized, emissivity 1); it is never in the masks."""
    with_camera: bool = False
    """Fixed in the lab, beside the turntable: it turns round the object with the camera."""
    camera_frame: bool = False
    """``center_m`` is in each view's camera frame (OpenCV: x right, y down, z forward,
    metres): it moves with the camera, like the camera's own body or the operator
    standing behind it. Such sources are never ``drawn`` (they are behind the lens)."""

    def __post_init__(self) -> None:
        if not self.radius_m > 0:
            raise InputError("hot_source.radius_m", f"must be > 0 m, got {self.radius_m!r}")
        if not self.t_K > 0:
            raise InputError("hot_source.t_K", f"must be a temperature > 0 K, got {self.t_K!r}")
        if self.camera_frame and (self.drawn or self.with_camera):
            raise InputError(
                "hot_source.camera_frame",
                "a source in the camera's frame is behind the lens: it cannot be drawn, and "
                "with_camera (the lab frame) does not apply",
            )


def hot_point_source(size_m: float, t_K: float = 373.15) -> HotSource:
    """A small hot lamp in the lab, above the camera and to its side: a highlight on the
    object's upper front."""
    return HotSource((0.8 * size_m, 2.0 * size_m, 2.0 * size_m), 0.2 * size_m, t_K, True, True)


def camera_body(t_K: float = 308.15) -> HotSource:
    """The thermal camera's own housing, a few kelvin above the room (a Boson-class core
    and its lens barrel): a 4 cm sphere just behind the lens, reflected by the surfaces
    that face the camera."""
    return HotSource((0.0, 0.0, -0.04), 0.04, t_K, drawn=False, camera_frame=True)


def operator(t_K: float = 306.15) -> HotSource:
    """The person at the camera: a 0.3 m sphere (the torso, clothing at ~33 °C) half a
    metre behind the camera and 0.3 m to its right, moving with it."""
    return HotSource((0.3, 0.0, -0.5), 0.3, t_K, drawn=False, camera_frame=True)


def hot_neighbour(size_m: float, t_K: float = 333.15) -> HotSource:
    """A warm object standing beside the target, just outside the frame, as seen from the
    camera: it lights one side of the object by reflection."""
    return HotSource((1.3 * size_m, 0.0, 0.35 * size_m), 0.35 * size_m, t_K, True, True)


def _check_mosaic(config: SimConfig) -> None:
    """The mosaic camera's layout, demosaicing and (when used) an even raw sensor."""
    from tpmvs.polarimetry.mosaic import DEMOSAIC_METHODS, parse_layout

    parse_layout(config.mosaic_layout, "mosaic_layout")
    if config.mosaic_demosaic not in DEMOSAIC_METHODS:
        raise InputError(
            "mosaic_demosaic", f"must be one of {DEMOSAIC_METHODS}, got {config.mosaic_demosaic!r}"
        )
    s = config.sensor
    if config.thermal_mosaic and (s.width % 2 or s.height % 2 or min(s.width, s.height) < 2):
        raise InputError(
            "sensor", f"a 2x2 mosaic needs an even width and height, got {s.width}x{s.height}"
        )


@dataclass(frozen=True)
class SimConfig:
    """Everything that defines a simulated multi-view thermal polarization capture."""

    n_views: int = 24
    """Number of turntable views, evenly spaced in azimuth."""
    elevation_deg: float = 20.0
    """Camera elevation above the table plane, degrees."""
    elevations_deg: tuple[float, ...] | None = None
    """Several camera rings, one elevation (degrees) each, ``n_views`` split over them
    (the first rings take the remainder; each ring's azimuths are staggered by half a
    step of the previous one). None: one ring at ``elevation_deg``."""
    distance_m: float | None = None
    """Camera-to-object-centre distance; None: the object fills ~``fill`` of the frame."""
    fill: float = 0.7
    """Fraction of the shorter image side the object's bounding sphere spans (auto distance)."""
    sensor: Sensor = field(default_factory=Sensor)
    """The thermal camera."""
    t_object_K: float = 318.15
    """Object temperature, kelvin (uniform unless ``temperature`` says otherwise)."""
    temperature: TemperatureField | None = None
    """Non-uniform object temperature (gradient, hot spot); None: ``t_object_K`` everywhere."""
    t_env_K: float = 296.15
    """Temperature of the uniform blackbody environment, kelvin."""
    eta: float | complex | tuple[float | complex, ...] = 1.5
    """Refractive index in the band: one value, or one per part (the tumbler has 2); a
    complex ``n + iκ`` (κ > 0) is a metal or an absorbing medium (``ALUMINIUM_ETA``)."""
    depolarization: float | tuple[float, ...] = 0.0
    """Rough surface: fraction of the linear polarization (s1, s2) lost, in [0, 1], one
    value or one per part; the Mueller matrix ``(1 − d) I + d D(1)`` (paper's D(ρ))."""
    band_m: tuple[float, float] = (8e-6, 14e-6)
    """Sensor band, metres."""
    reflect_env: bool = True
    """Add the reflection of the environment (False: pure emission, for tests)."""
    reflect_self: bool = True
    """Mirror rays that hit the object itself reflect its own blackbody radiance."""
    hot_sources: tuple[HotSource, ...] = ()
    """Hot spheres reflected specularly by the object."""
    extinction_ratio: float | None = None
    """Polarizer extinction ratio (max/min transmission); None: an ideal polarizer."""
    angles_deg: tuple[float, ...] = (0.0, 45.0, 90.0, 135.0)
    """Polarizer angles, degrees, from +u towards +v."""
    netd_K: float = 0.04
    """Noise-equivalent temperature difference of one frame, kelvin (0: no noise)."""
    n_average: int = 1
    """Frames averaged per polarizer image (noise σ / sqrt(n_average))."""
    counts14: bool = False
    """Write images as 14-bit counts (uint16) instead of float32 radiance."""
    seed: int = 0
    """Seed of the noise generator: the same seed gives the same scene."""
    visible: bool = False
    """Also render visible polarization images with Mitsuba (needs ``tpmvs[visible]``)."""
    material: str = "plastic"
    """Visible material: plastic, glass, conductor or ceramic."""
    visible_spp: int = 64
    """Visible samples per pixel."""
    visible_size: tuple[int, int] = (612, 512)
    """Visible image (width, height); the focal length scales with the width."""
    stereo_baseline_m: float = 0.05
    """Visible camera offset along the thermal camera's +x axis, metres."""
    subpixels: int = 1
    """Thermal rays per pixel side: each pixel averages s×s rays' Stokes vectors, so that
    a silhouette pixel mixes object and room as a real lens's blur of about a pixel does
    (the mask: pixels at least half covered). 1: one ray through the pixel's centre."""
    thermal_mosaic: bool = False
    """Single-shot camera: a 2x2 micro-polarizer mosaic on the focal plane instead of a
    rotating polarizer (``sensor`` is then the raw array; ``angles_deg`` is not used)."""
    mosaic_layout: tuple[tuple[float, float], tuple[float, float]] = ((90.0, 45.0), (135.0, 0.0))
    """Polarizer angle, degrees, of the sub-pixel at (row, column) of each 2x2 super-pixel."""
    mosaic_demosaic: str = "centred"
    """Raw mosaic -> polarizer images: ``centred`` (half resolution, every angle
    interpolated to the super-pixel's centre), ``superpixel`` (half resolution, each
    angle where its sample lies) or ``bilinear``."""

    def __post_init__(self) -> None:
        # (ok, rule) per field; NaN fails every comparison, so it is refused too
        checks = {
            "n_views": (self.n_views >= 1, "must be at least 1 view"),
            "elevation_deg": (-90 < self.elevation_deg < 90, "must be in (-90, 90) degrees"),
            "elevations_deg": (
                self.elevations_deg is None
                or (
                    0 < len(self.elevations_deg) <= self.n_views
                    and all(-90 < e < 90 for e in self.elevations_deg)
                ),
                "must be 1 to n_views elevations, each in (-90, 90) degrees",
            ),
            "t_object_K": (self.t_object_K > 0, "must be a temperature > 0 K (kelvin)"),
            "t_env_K": (self.t_env_K > 0, "must be a temperature > 0 K (kelvin)"),
            "netd_K": (self.netd_K >= 0, "must be >= 0 K (0: no noise)"),
            "n_average": (self.n_average >= 1, "must be at least 1 frame"),
            "fill": (0 < self.fill <= 1, "must be in (0, 1]"),
            "distance_m": (
                self.distance_m is None or self.distance_m > 0,
                "must be a distance > 0 m",
            ),
            "band_m": (0 < self.band_m[0] < self.band_m[1], "must be (lo, hi) with 0 < lo < hi"),
            "extinction_ratio": (
                self.extinction_ratio is None or self.extinction_ratio > 1,
                "must be T_max/T_min > 1 (None: ideal polarizer)",
            ),
            "eta": (
                all(_eta_ok(e) for e in self.etas),
                "must be a refractive index > 1, or complex n + iκ with n > 0, κ > 0",
            ),
            "depolarization": (
                all(0 <= d <= 1 for d in self.depolarizations),
                "must be a fraction in [0, 1] (one value or one per part)",
            ),
            "angles_deg": (
                len({round(a % 180.0, 6) for a in self.angles_deg}) >= 3,
                "needs at least 3 distinct polarizer angles mod 180 degrees",
            ),
            "visible_spp": (self.visible_spp >= 1, "must be at least 1 sample per pixel"),
            "subpixels": (
                isinstance(self.subpixels, int)
                and not isinstance(self.subpixels, bool)
                and 1 <= self.subpixels <= 8,
                "must be an integer from 1 to 8 (rays per pixel side)",
            ),
        }
        for name, (ok, rule) in checks.items():
            if not ok:
                raise InputError(name, f"{rule}, got {getattr(self, name)!r}")
        _check_mosaic(self)

    @property
    def etas(self) -> tuple[float | complex, ...]:
        """Refractive index per part (complex where it is a metal)."""
        values = self.eta if isinstance(self.eta, (tuple, list)) else (self.eta,)
        return tuple(_as_eta(e) for e in values)

    @property
    def depolarizations(self) -> tuple[float, ...]:
        """Depolarization factor per part."""
        d = self.depolarization
        return tuple(float(x) for x in d) if isinstance(d, (tuple, list)) else (float(d),)

    @property
    def angles_rad(self) -> np.ndarray:
        """``(A,)`` polarizer angles, radians."""
        return np.deg2rad(np.asarray(self.angles_deg, dtype=np.float64))

    def to_json(self) -> dict:
        """The resolved config as plain JSON types (stored in ``scene.json``)."""
        d = asdict(self)
        d["sensor"]["f_px"] = self.sensor.f_px
        etas = [eta_to_json(e) for e in self.etas]
        d["eta"] = etas if isinstance(self.eta, (tuple, list)) else etas[0]
        return d


def _as_eta(e: float | complex) -> float | complex:
    e = complex(e)
    return e if e.imag != 0 else e.real


def _eta_ok(e: float | complex) -> bool:
    if isinstance(e, complex):
        return bool(np.isfinite(e) and e.real > 0 and e.imag > 0)
    return bool(e > 1)


def eta_to_json(e: float | complex) -> float | dict:
    """A refractive index as JSON: a number, or ``{"n": n, "k": κ}`` when complex."""
    return {"n": e.real, "k": e.imag} if isinstance(e, complex) else float(e)
