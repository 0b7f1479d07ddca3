"""Non-uniform object temperature: a gradient from a heated base, a hot spot.

A :class:`TemperatureField` gives the surface temperature at any point of the object,
in closed form, so that one object can hold both polarization phases (AoLP = φ where
it is warmer than what it reflects, φ + π/2 where it is colder). The simulator uses
it for the emission of every surface point and for the radiance a point receives
from the object itself (a mirror ray that hits the object); the scene's ground truth
holds it per vertex of ``gt/mesh.ply`` (``gt/vertex_temperature_K.npy``).

Kinds (``s = (z − z_bottom)/(z_top − z_bottom)`` clipped to [0, 1], world z up):

* ``"uniform"``: ``T = t_object_K`` everywhere;
* ``"gradient"``, ``profile="linear"``: ``T = T_b + (T_t − T_b) s``;
* ``"gradient"``, ``profile="heated_base"``: the steady state of a fin standing on a
  heater, ``T = T_t + (T_b − T_t) (e^(−s/λ) − e^(−1/λ)) / (1 − e^(−1/λ))`` with the
  decay length λ = ``decay`` (a fraction of the height): ``T_b`` at the base, ``T_t``
  at the top, most of the drop within λ of the base;
* ``"hot_spot"``: ``T = t_object_K + (T_peak − t_object_K) · ½(1 + cos(π d / r))`` for
  distances ``d < r`` to ``center_m``, ``t_object_K`` beyond (a smooth bump of radius r).

Geometry left as None (``z_bottom_m``/``z_top_m``, ``center_m``) is taken from the mesh
by :meth:`TemperatureField.for_mesh`, which :func:`tpmvs.simulate.simulate_scene`
calls before rendering; ``scene.json["simulation"]`` records the resolved field.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from tpmvs.errors import InputError

if TYPE_CHECKING:
    import trimesh

    from tpmvs.simulate.config import SimConfig

KINDS = ("uniform", "gradient", "hot_spot")
PROFILES = ("linear", "heated_base")


@dataclass(frozen=True)
class TemperatureField:
    """Surface temperature of the object, kelvin, as a closed form of the position."""

    kind: str = "uniform"
    """``"uniform"``, ``"gradient"`` (along world z) or ``"hot_spot"``."""
    t_bottom_K: float | None = None
    """Gradient: temperature at the object's bottom (the heated base), kelvin."""
    t_top_K: float | None = None
    """Gradient: temperature at the object's top, kelvin."""
    profile: str = "linear"
    """Gradient: ``"linear"`` in z, or ``"heated_base"`` (exponential fall from the base)."""
    decay: float = 0.3
    """Heated base: decay length as a fraction of the object's height, > 0."""
    z_bottom_m: float | None = None
    """Gradient: world z of the bottom, metres; None: the mesh's lowest point."""
    z_top_m: float | None = None
    """Gradient: world z of the top, metres; None: the mesh's highest point."""
    center_m: tuple[float, float, float] | None = None
    """Hot spot: centre, world metres; None: the surface point the first camera sees at
    the object's mid-height (on its +y side)."""
    radius_m: float | None = None
    """Hot spot: radius beyond which the temperature is ``t_object_K``, metres; None:
    a quarter of the object's bounding-box diagonal."""
    t_peak_K: float | None = None
    """Hot spot: temperature at the centre, kelvin."""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise InputError("temperature.kind", f"must be one of {KINDS}, got {self.kind!r}")
        if self.kind == "gradient":
            for name in ("t_bottom_K", "t_top_K"):
                v = getattr(self, name)
                if v is None or not v > 0:
                    raise InputError(
                        f"temperature.{name}", f"a gradient needs a temperature > 0 K, got {v!r}"
                    )
            if self.profile not in PROFILES:
                raise InputError(
                    "temperature.profile", f"must be one of {PROFILES}, got {self.profile!r}"
                )
            if not self.decay > 0:
                raise InputError("temperature.decay", f"must be > 0, got {self.decay!r}")
            if None not in (self.z_bottom_m, self.z_top_m) and not self.z_top_m > self.z_bottom_m:
                raise InputError(
                    "temperature.z_top_m",
                    f"must be above z_bottom_m ({self.z_bottom_m}), got {self.z_top_m!r}",
                )
        if self.kind == "hot_spot":
            if self.t_peak_K is None or not self.t_peak_K > 0:
                raise InputError(
                    "temperature.t_peak_K",
                    f"a hot spot needs a temperature > 0 K, got {self.t_peak_K!r}",
                )
            if self.radius_m is not None and not self.radius_m > 0:
                raise InputError("temperature.radius_m", f"must be > 0 m, got {self.radius_m!r}")

    def for_mesh(self, mesh: trimesh.Trimesh) -> TemperatureField:
        """The field with its geometry left as None taken from ``mesh`` (world metres)."""
        lo, hi = np.asarray(mesh.bounds[0]), np.asarray(mesh.bounds[1])
        if self.kind == "gradient":
            return dataclasses.replace(
                self,
                z_bottom_m=float(lo[2]) if self.z_bottom_m is None else self.z_bottom_m,
                z_top_m=float(hi[2]) if self.z_top_m is None else self.z_top_m,
            )
        if self.kind == "hot_spot":
            center = self.center_m
            if center is None:
                mid = 0.5 * (lo + hi)
                # the front surface point at mid-height: the vertex nearest to the
                # bounding box's +y face there
                target = np.array([mid[0], hi[1], mid[2]])
                v = np.asarray(mesh.vertices)
                center = tuple(float(c) for c in v[np.argmin(np.linalg.norm(v - target, axis=1))])
            radius = self.radius_m
            if radius is None:
                radius = 0.25 * float(np.linalg.norm(hi - lo))
            return dataclasses.replace(self, center_m=center, radius_m=radius)
        return self

    def surface_temperature(self, points_m: np.ndarray, config: SimConfig) -> np.ndarray:
        """``(N,)`` float64 temperature, kelvin, at world points ``points_m`` ``(N, 3)``.

        ``config.t_object_K`` is the temperature of a uniform field and the base of a
        hot spot. Geometry must be resolved (:meth:`for_mesh`).
        """
        p = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        base = float(config.t_object_K)
        if self.kind == "uniform":
            return np.full(len(p), base)
        if self.kind == "gradient":
            if self.z_bottom_m is None or self.z_top_m is None:
                raise InputError("temperature", "gradient heights unresolved: call for_mesh(mesh)")
            s = np.clip((p[:, 2] - self.z_bottom_m) / (self.z_top_m - self.z_bottom_m), 0, 1)
            tb, tt = float(self.t_bottom_K), float(self.t_top_K)
            if self.profile == "linear":
                return tb + (tt - tb) * s
            lam = float(self.decay)
            tail = np.exp(-1.0 / lam)
            return tt + (tb - tt) * (np.exp(-s / lam) - tail) / (1.0 - tail)
        if self.center_m is None or self.radius_m is None:
            raise InputError("temperature", "hot spot geometry unresolved: call for_mesh(mesh)")
        d = np.linalg.norm(p - np.asarray(self.center_m, dtype=np.float64), axis=1)
        bump = np.where(d < self.radius_m, 0.5 * (1 + np.cos(np.pi * d / self.radius_m)), 0.0)
        return base + (float(self.t_peak_K) - base) * bump

    def extremes(self, config: SimConfig) -> tuple[float, float]:
        """``(min, max)`` temperature the field can take, kelvin (for count ranges)."""
        if self.kind == "gradient":
            ts = (float(self.t_bottom_K), float(self.t_top_K))
        elif self.kind == "hot_spot":
            ts = (float(config.t_object_K), float(self.t_peak_K))
        else:
            ts = (float(config.t_object_K),) * 2
        return min(ts), max(ts)


def surface_temperature(points_m: np.ndarray, config: SimConfig) -> np.ndarray:
    """``(N,)`` temperature, kelvin, of ``config``'s object at world points ``(N, 3)``:
    ``config.temperature`` (resolved), or ``t_object_K`` everywhere when it is None."""
    field = config.temperature if config.temperature is not None else TemperatureField()
    return field.surface_temperature(points_m, config)
