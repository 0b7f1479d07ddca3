"""Scenes from meshes: built-in objects, ray-cast thermal polarization images, and the
hook to the visible (Mitsuba) renderer.

```python
from tpmvs.simulate import SimConfig, load_object, simulate_scene
scene = simulate_scene(load_object("vase"), "vase-scene", SimConfig(n_views=24))
```
"""

from tpmvs.simulate.config import HotSource, Sensor, SimConfig, hot_neighbour, hot_point_source
from tpmvs.simulate.objects import BUILTINS, builtin_mesh, load_object, part_ids
from tpmvs.simulate.scene import render_thermal, simulate_scene, thermal_cameras

__all__ = [
    "BUILTINS",
    "HotSource",
    "Sensor",
    "SimConfig",
    "builtin_mesh",
    "hot_neighbour",
    "hot_point_source",
    "load_object",
    "part_ids",
    "render_thermal",
    "simulate_scene",
    "thermal_cameras",
]
