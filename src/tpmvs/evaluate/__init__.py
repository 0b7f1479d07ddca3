"""Evaluation of reconstructions: ICP alignment, Chamfer distance and F-score,
normal angular error over the ground-truth views, error maps and ``metrics.json``.
"""

from tpmvs.evaluate.align import ALIGN_KINDS, Alignment, align_meshes, icp_align
from tpmvs.evaluate.distances import (
    ChamferResult,
    chamfer,
    closest_point_on_triangles,
    load_mesh,
    point_to_surface,
    sample_surface,
)
from tpmvs.evaluate.normals import (
    NormalErrorResult,
    angular_error_deg,
    normal_error,
    render_normal_map,
    render_normal_maps,
)
from tpmvs.evaluate.report import normals_to_rgb, save_error_map, write_json
from tpmvs.evaluate.run import METRICS_FILE, evaluate_run

__all__ = [
    "ALIGN_KINDS",
    "METRICS_FILE",
    "Alignment",
    "ChamferResult",
    "NormalErrorResult",
    "align_meshes",
    "angular_error_deg",
    "chamfer",
    "closest_point_on_triangles",
    "evaluate_run",
    "icp_align",
    "load_mesh",
    "normal_error",
    "normals_to_rgb",
    "point_to_surface",
    "render_normal_map",
    "render_normal_maps",
    "sample_surface",
    "save_error_map",
    "write_json",
]
