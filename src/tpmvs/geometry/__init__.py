"""Cameras, rays, projections and scene normalisation (SPEC §1 conventions).

All functions accept NumPy arrays or torch tensors and return the same kind.
"""

from tpmvs.geometry.camera import (
    Camera,
    camera_center,
    compose_world_mat,
    decompose_world_mat,
    look_at,
    pixel_grid,
    pixel_rays,
    project,
    to_camera,
    turntable_cameras,
)
from tpmvs.geometry.normalize import bounding_sphere_scale_mat, normal_azimuth, zenith_angle

__all__ = [
    "Camera",
    "bounding_sphere_scale_mat",
    "camera_center",
    "compose_world_mat",
    "decompose_world_mat",
    "look_at",
    "normal_azimuth",
    "pixel_grid",
    "pixel_rays",
    "project",
    "to_camera",
    "turntable_cameras",
    "zenith_angle",
]
