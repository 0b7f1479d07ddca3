"""Sphere tracing, differentiable surface points, visibility and normal maps.

Field-agnostic: everything takes an :class:`tpmvs.fields.SDFField` and works in
normalised coordinates (see :class:`ViewSet`).
"""

from tpmvs.render.normal_maps import render_normal_maps, surface_normals
from tpmvs.render.surface import differentiable_surface_points
from tpmvs.render.tracing import RayHits, TraceConfig, eval_sdf, sphere_chord, trace_rays
from tpmvs.render.views import ViewSet, split_scale_mat
from tpmvs.render.visibility import Projection, VisibilityConfig, project_to_views, visibility

__all__ = [
    "Projection",
    "RayHits",
    "TraceConfig",
    "ViewSet",
    "VisibilityConfig",
    "differentiable_surface_points",
    "eval_sdf",
    "project_to_views",
    "render_normal_maps",
    "sphere_chord",
    "split_scale_mat",
    "surface_normals",
    "trace_rays",
    "visibility",
]
