"""SDF fields in normalised coordinates (SPEC §4 MLP; grids plug in here).

``make_field(cfg)`` builds the field a :class:`FieldConfig` names; every field
implements :class:`SDFField`.
"""

from __future__ import annotations

import importlib

from tpmvs.errors import InputError
from tpmvs.fields.analytic import AnalyticEllipsoid, AnalyticSphere
from tpmvs.fields.base import FieldConfig, SDFField
from tpmvs.fields.mlp import MLPSDF

FIELD_KINDS = ("mlp", "grid")


def make_field(cfg: FieldConfig) -> SDFField:
    """Build the field named by ``cfg.kind``.

    ``"grid"`` imports ``tpmvs.fields.grid`` lazily and calls its
    ``make_grid_field(cfg)``.

    Raises:
        InputError: for an unknown kind or a grid module that is not installed.
    """
    if cfg.kind == "mlp":
        return MLPSDF(cfg)
    if cfg.kind == "grid":
        try:
            grid = importlib.import_module("tpmvs.fields.grid")
        except ModuleNotFoundError as e:
            raise InputError("field.kind", f"'grid' needs tpmvs.fields.grid ({e})") from e
        return grid.make_grid_field(cfg)
    raise InputError("field.kind", f"unknown field kind {cfg.kind!r}; use one of {FIELD_KINDS}")


__all__ = [
    "FIELD_KINDS",
    "MLPSDF",
    "AnalyticEllipsoid",
    "AnalyticSphere",
    "FieldConfig",
    "SDFField",
    "make_field",
]
