"""3D thermography: temperature and refractive index on a reconstructed mesh.

The shape gives every vertex's zenith angle in every view; the DoLP at a known
angle gives the refractive index η (with the reflected environment accounted
for); angle and η give the emissivity, hence the temperature. Layer: above
``recon``/``baselines`` (it reads their outputs), below ``evaluate`` and ``cli``.

* :func:`observe` — visibility, angles and Stokes of every (vertex, view).
* :func:`estimate_temperature_eta` — joint per-vertex ``(T, η)`` with uncertainty.
* :func:`measure` / :func:`run_thermography` — from a mesh and a scene folder to
  ``OUT/thermography/`` (PLY with per-vertex properties, coloured PLY, renders,
  ``summary.json``).
"""

from tpmvs.thermography.estimate import (
    ThermographyConfig,
    ThermographyResult,
    estimate_temperature_eta,
    model,
    naive_temperature,
)
from tpmvs.thermography.observe import Observations, observe
from tpmvs.thermography.radiometry import Radiometry, environment_radiance, scene_radiometry
from tpmvs.thermography.run import measure, run_thermography

__all__ = [
    "Observations",
    "Radiometry",
    "ThermographyConfig",
    "ThermographyResult",
    "environment_radiance",
    "estimate_temperature_eta",
    "measure",
    "model",
    "naive_temperature",
    "observe",
    "run_thermography",
    "scene_radiometry",
]
