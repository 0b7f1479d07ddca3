"""Typed training configuration and the named presets (``small``, ``fast``, ``paper``).

``paper`` is SPEC §4 verbatim. ``small`` is the same method sized for a CPU.
``fast`` starts as a copy of ``small``; the fast-preset module replaces the
entry. One epoch is ``steps_per_epoch`` iterations (default: as many as
views, IDR's one-image-per-iteration convention), each of ``batch_pixels``
pixels drawn from all views.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import typing
from dataclasses import dataclass
from typing import Any

from tpmvs.errors import InputError
from tpmvs.fields.base import FieldConfig
from tpmvs.render.tracing import TraceConfig
from tpmvs.render.visibility import VisibilityConfig


@dataclass
class TrainConfig:
    """Everything the trainer needs besides the scene."""

    method: str = "tpmvs"
    """Data term: ``tpmvs`` (TSC), or a registered baseline (``mvas``, ``idr``)."""
    modality: str = "thermal"
    """Which modality of the scene to fit."""
    field: FieldConfig = dataclasses.field(default_factory=FieldConfig)
    """The SDF network."""
    epochs: int = 50
    """Number of epochs."""
    steps_per_epoch: int | None = None
    """Iterations per epoch; None: one pass over the sampling domain (MVAS's epoch:
    ``ceil(domain pixels / batch_pixels)``)."""
    batch_pixels: int = 4096
    """Pixels per iteration, drawn from all views."""
    pixel_sampling: str = "uniform"
    """``uniform`` over all pixels, or ``mask``: ``mask_fraction`` from inside masks."""
    sample_domain: str = "image"
    """Where uniform pixels come from: the whole ``image``, the ``sphere``'s footprint
    (pixels whose rays meet the unit sphere; the others carry no signal) or the
    mask grown by ``band_px`` pixels (``band``, what MVAS trains on)."""
    band_px: int = 31
    """Width of the background ring of ``sample_domain="band"`` (MVAS: 31 pixels)."""
    mask_fraction: float = 0.5
    """Share of in-mask pixels for ``pixel_sampling="mask"``."""
    edge_fraction: float = 0.0
    """Share of each batch drawn from the pixels within ``edge_px`` of a mask's boundary,
    on either side (thin parts, gaps, silhouettes); taken out of the uniform share."""
    edge_px: int = 2
    """Half-width of the boundary band of ``edge_fraction``, pixels."""
    residual_fraction: float = 0.0
    """Share of each batch drawn in proportion to the current field's TSC residual at each
    pixel (a lost part scores the most), rescored at every depth-map refresh
    (``tpmvs.recon.focus``); taken out of the in-mask share (``mask_fraction``), so the
    background keeps its pixels. Needs
    ``visibility="depth"``; method ``tpmvs`` only (others sample as without it). 0: off.
    Not in ``fast``: the score finds the error (2.6–4.1× the mean on spot and grooved),
    but it finds the noisiest AoLP too, and training on it made spot 1.45–1.75× worse
    at 0.1–0.25 and grooved 0.96–1.51× (``benchmarks/results/suite.md``)."""
    residual_from: float = 0.0
    """Share of the steps after which ``residual_fraction`` starts (before it, the
    in-mask share is drawn uniformly)."""
    lr: float = 1e-3
    """Adam learning rate."""
    lr_warmup_steps: int = 0
    """Linear learning-rate warm-up over this many iterations (0: none; SPEC §4 has none)."""
    lr_final_factor: float = 1.0
    """Learning rate at the end as a fraction of ``lr`` (exponential decay; 1: constant)."""
    lambda_silhouette: float = 50.0
    """Initial silhouette weight λ₁."""
    silhouette_decay: float = 0.5
    """Factor applied to λ₁ every ``silhouette_every`` epochs."""
    silhouette_every: int = 10
    """Epochs between λ₁ decays."""
    lambda_eikonal: float = 0.1
    """Eikonal weight λ₂."""
    lambda_carve: float = 0.0
    """Weight of the free-space term from the polarimetric sweep (``tpmvs.recon.polsweep``:
    depth from the AoLP and DoLP of neighbouring views, then the rays in front of the
    fused points are emptied); carves concavities no silhouette reaches. 0: off. Needs
    Stokes images: on a scene of AoLP maps only it is skipped with a warning (and the
    reason in ``config.json`` → ``carve_report``). It belongs to ``method="tpmvs"`` on
    thermal images; the baselines (``mvas``, ``idr``) run without it."""
    lambda_points: float = 0.0
    """Weight of the pull of the surface onto the sweep's fused points (a Huber of the
    SDF at the points, in pixels; the sweep runs when either weight is > 0). 0: off."""
    points_until: float = 1.0
    """Share of the training steps after which ``lambda_points`` is off (1: never). The
    pull places the surface in concavities early; without it at the end, the normals
    follow the TSC term alone (the points are noisier than the AoLP's normals)."""
    points_fade: float = 0.0
    """The pull's weight falls linearly to 0 over this share of the steps before
    ``points_until`` (0: it stops at once)."""
    points_floor: float = 0.0
    """Share of ``lambda_points`` that stays on after ``points_until`` (0: the pull
    stops). Not in ``fast``: 0.1 kept grooved's grooves (0.88×) and made spot 1.72×
    worse; the points' scatter and the few wrong ones between its legs pull the surface
    (``benchmarks/results/suite.md``, fourteenth session)."""
    points_deadzone_px: float = 0.0
    """Fused points within this many pixels of the surface do not pull it (the pull is
    on the distance beyond). 0: every point pulls. Kept to the end of training
    (``points_until=1``) with 1.5 px, it spared the smooth objects' normals (sphere
    0.80×, spot 0.99×) but lost grooved's shallow grooves (observed Chamfer 1.86×),
    so ``fast`` does not use it (``benchmarks/results/suite.md``)."""
    carve_ref_points: int = 0
    """With fewer fused points than this, ``lambda_carve`` and ``lambda_points`` shrink
    in proportion (× points / ``carve_ref_points``), so that each point's ray gets no
    more samples than with this many (the samples are spread over the points). 0: off.
    On a cold spot the sweep keeps 1684 points against 6015 at 45 °C; at full weight
    its carve grew surface inside the head (observed Chamfer 1.2–1.6× worse)."""
    carve_points: int = 1024
    """Free-space samples per iteration of the carve term."""
    carve_margin_px: float = 3.0
    """The free segment ends this many pixels (at the point's depth) before the point."""
    carve_eta: float = 1.5
    """Refractive index for the carve term's DoLP → zenith inversion."""
    carve_occluded_deg: float = 0.0
    """The sweep leaves out of a depth's cost the neighbour views that disagree by this
    many degrees or more (a wall in front of the point), if 3 remain
    (``SweepConfig.occluded_deg``). 0: every neighbour counts."""
    carve_mask_level: float = 0.99
    """The sweep takes a depth as off a neighbour's silhouette (free space) where that
    view's bilinear mask is at most this (``SweepConfig.mask_level``). ``fast`` uses
    0.01 (within a pixel of the silhouette is inside) with ``carve_occluded_deg=20``;
    with 0.99 the sphere's underside seen by a second ring was dented (0.235 %
    observed, 0.070 % with 0.01)."""
    carve_neighbours: int = 6
    """Neighbour views the sweep compares with each reference view (and that fusion
    asks to confirm a depth, ``SweepConfig.neighbours``); at least 3. 8 placed the
    points closer on every suite object but left the meshes within the seed spread
    (geometric mean 0.97×) for 1.2–2.4× the sweep's time, so ``fast`` keeps 6."""
    carve_min_sep_deg: float = 0.0
    """The sweep's neighbours lie at least this far apart in direction, and from the
    reference view (``SweepConfig.min_sep_deg``): a capture of more views keeps the
    baseline of 24. 0: the nearest ``carve_neighbours`` views. ``fast`` uses 10: with
    48 views on a ring the nearest 6 made finned 1.9x and the penguin 1.2x worse than 24
    views; spread, 0.525 and 0.221 % (24 views: 0.484, 0.239). Captures of 24 views, on
    one ring or two, keep the same neighbours in the same order."""
    carve_free_views: int = 0
    """The sweep's fusion drops a point that this many other views see through (their
    depths there lie farther, ``SweepConfig.free_views``). 0: off (1 filled finned's
    gaps: ``benchmarks/results/suite.md``)."""
    carve_hull_px: float = 0.0
    """The sweep's fusion drops a point more than this many pixels outside a view's mask
    (``SweepConfig.hull_px``): off the surface by at least that much, whatever its views
    agreed on. 0: off. Not in ``fast``: 1.5 drops 2–15 % of the points, and the suite
    moved by 0.986× (geometric mean; spot 1.08×), inside the seed spread."""
    lambda_dolp: float = 0.0
    """Weight of the zenith term: in every view that sees a surface point, the DoLP of
    the emission alone (``|s12| / |s0 − B_env|``, the room read off the background,
    :func:`tpmvs.recon.polsweep.emission_dolp`) against the paper's DoLP–zenith relation
    (Eq. 17, ``dolp_eta``) at the current normal's zenith. The AoLP says nothing about
    how far a normal leans towards or away from a camera it faces; the DoLP does, so
    this should hold the tilt of walls that all views see from one elevation. Thermal
    Stokes images only (skipped with a warning otherwise). 0: off. Not in ``fast``: on
    grooved and spot it made the observed Chamfer 1.11× and 1.16× worse at weight 30
    with the source view, 1.3–2.9× with all views (``benchmarks/results/suite.md``)."""
    dolp_eta: float = 1.5
    """Refractive index of the zenith term's DoLP model (``lambda_dolp``)."""
    dolp_max_zenith_deg: float = 60.0
    """The zenith term leaves out the views that see a point at more than this zenith
    (at the current normal). Towards grazing view the DoLP climbs steeply across a
    pixel, and the lookups between pixel centres miss the model by 0.04–0.1 (at
    65–90°, on grooved's true surface) against 0.003–0.004 below 50°."""
    dolp_views: str = "source"
    """Which views the zenith term reads: ``source``, only the pixel whose ray found the
    point (its DoLP is read where the ray is, whatever the surface's error), or
    ``all`` the views that see it, at the point's projection (as TSC does)."""
    dolp_gain: str = "fit"
    """``fit``: the model DoLP is scaled by the least-squares gain of each batch, so only
    how the DoLP changes with the zenith counts, not its level (a wrong ``dolp_eta``, a
    rough surface's lost polarization); ``fixed``: gain 1 (η known)."""
    lambda_tv: float = 0.0
    """Weight of the field's ``tv_loss()`` smoothness prior (grid fields only; 0: off)."""
    eikonal_points: int | None = None
    """Uniform Eikonal samples in [-1, 1]³ per iteration; None: ``batch_pixels``."""
    alpha_init: float = 50.0
    """Initial silhouette sharpness α."""
    alpha_factor: float = 2.0
    """Factor applied to α every ``alpha_every`` epochs."""
    alpha_every: int = 10
    """Epochs between α increases."""
    alpha_max: float = 1600.0
    """Cap on α."""
    visibility: str = "trace"
    """``trace`` (march towards each camera) or ``depth`` (``tpmvs.render.depth_visibility``)."""
    depth_every: int = 50
    """``visibility="depth"``: iterations between depth-map refreshes."""
    depth_factor: int = 2
    """``visibility="depth"``: depth-map downsampling relative to the images."""
    surface_points: str = "implicit"
    """``implicit``: surface points move with θ (IDR's implicit-differentiation formula);
    ``detached``: normals are taken at the traced points held fixed (MVAS's code)."""
    tsc_weighting: str = "none"
    """``none`` or ``reliability`` (``tpmvs.recon.reliability.aolp_reliability`` weights)."""
    reliability_noise: float | None = None
    """Noise level handed to ``aolp_reliability`` (s0 units); None: its default."""
    mosaic_ifov: float = 10.0
    """Mosaic (division-of-focal-plane) scenes only, with ``tsc_weighting="reliability"``:
    a pixel whose s0 changes across its 3×3 neighbourhood by ``q`` times its polarized
    magnitude keeps ``1 / (1 + q / mosaic_ifov)`` of its weight
    (:func:`tpmvs.recon.reliability.ifov_factor`); 0: off. 10 was chosen on spot and
    grooved against 30 and off; on the 11 objects of the suite not tuned on it gives
    0.93× the observed Chamfer of off, and better normals on 10
    (``benchmarks/results/mosaic.md``)."""
    phase: str = "emission"
    """Emission- or reflection-dominated AoLP (``tpmvs.recon.phase``): ``emission``
    (AoLP = φ everywhere, the paper), ``scene`` (one phase per scene from the object's
    s0 against the background's), ``pixel`` (per pixel from the same test) or ``latent``
    (``pixel`` as a prior, then per observation the phase the current normal fits)."""
    phase_margin: float = 0.05
    """``latent``: how much better (squared sine) the other phase must fit to be taken."""
    phase_latent_start: float = 0.25
    """``latent``: share of the training run on the ``pixel`` prior alone before the
    per-observation choice starts (the first normals are the initial sphere's)."""
    trace: TraceConfig = dataclasses.field(default_factory=TraceConfig)
    """Sphere tracer of the camera rays."""
    vis: VisibilityConfig = dataclasses.field(default_factory=VisibilityConfig)
    """Occlusion tracer of the visibility test."""
    mesh_resolution: int = 256
    """Marching-cubes grid points per axis over [-1, 1]³."""
    largest_component: bool = True
    """Keep only the largest connected component of the mesh."""
    component_share: float = 1.0
    """With ``largest_component``, also keep every other connected component with at
    least this share of the largest one's faces (1: the largest only). Thin parts whose
    link to the body the field lost (a rod seen only against the body) survive."""
    silhouette_components: bool = False
    """With ``largest_component``, also keep every component that alone covers mask
    pixels in at least two views (:func:`tpmvs.recon.mesh.needed_components`): a thin
    part cut from the body stays, a shell enclosed by it or a floater does not."""
    mesh_hull_px: float | None = None
    """Clip the mesh to the silhouettes' visual hull grown by this many pixels
    (:func:`tpmvs.recon.hull.hull_sdf`): the field's solid intersected with the hull, so
    a sheet or blob that sticks out of a view's mask is cut off. None: no clip. A
    surface inside the grown hull is meshed exactly as without it. ``fast`` uses 1: at
    seed 1 the spindle grew a sheet beside its rod's lost tip, 10 px wide where the mask
    is 2, and the clip took its observed Chamfer from 0.145 to 0.056 %; on the suite
    (one ring, seed 0) penguin 0.93x, grooved 0.94x, the spindle 0.89x, the other ten
    1.00-1.01x, for 4-5 s more of marching cubes (``benchmarks/results/suite.md``)."""
    mesh_hull_level: float | None = 0.3
    """With ``mesh_hull_px``: the clip's silhouettes are the masks grown into every
    connected pixel whose s0 still shows this share of the object's contrast over the
    room (:func:`tpmvs.recon.hull.grown_masks`; 0.3 is the cut ``tpmvs ingest`` makes
    masks with), so a thin part that falls under a mask in some views is not cut off.
    None: the masks as they are (before 2026-12-25). With 12 + 12 views on two rings
    and a lens's blur, the plain masks lost the spindle's rod tip (coverage 0.983, the
    top band's recall 0); grown, it stays (``benchmarks/results/suite.md``)."""
    grid_cell_px: float | None = None
    """With a grid field: the finest level's cell may be at most this many pixels wide
    at the object (the views' median pixel footprint at the origin). Where it is wider,
    ``max_res`` doubles until it is not, and a level that would need more than 2^21
    dense rows is hashed into 2^21 (``hash_log2=21``), unless the options set their
    own. None: ``grid_options`` as given (``fast``). With 2, a 320x256 capture keeps
    ``fast``'s 128 (1.1-1.4 px a cell), a 640x512 one gets 256 (``config.json`` →
    ``resolved_grid``); not in ``fast`` because the finer grid lost on spot, the vase
    and finned (``benchmarks/results/suite.md``, thirteenth session)."""
    average_from: float | None = None
    """Mesh (and write the normal maps of) the mean of the field's parameters over the
    steps after this share of them (Polyak–Ruppert averaging,
    :mod:`tpmvs.recon.averaging`), not the last step's field. None: the last step's.
    The checkpoint keeps both, so ``--resume`` goes on averaging and a finished run can
    be meshed either way. Not in ``fast``, whose learning rate falls to a tenth: the mean
    of its last 25 % of steps gave spot 1.00× and grooved 0.97× (the same training)."""
    average_decay: float = 0.0
    """With ``average_from``: 0 for the plain mean; in (0, 1) for a moving average that
    weighs each step by ``decay`` less than the next (about ``1/(1-decay)`` steps)."""
    normal_maps: bool = True
    """Write the normal map of every view at the end."""
    confidence_map: bool = True
    """Write ``confidence.ply``, ``confidence.png`` and ``confidence.json`` at the end:
    per mesh vertex, the effective views of polarization that hold it and the AoLP
    residual there (:mod:`tpmvs.recon.confidence`; ``method="tpmvs"`` on thermal images
    only; without the image noise, no reliability weights). Grey in the picture: less
    than one effective view, where the silhouettes alone placed it."""
    seed: int = 0
    """Random seed (parameters, pixel sampling, Eikonal points)."""
    device: str = "auto"
    """``auto``, ``cpu``, ``cuda`` or any torch device string."""
    cpu_threads: int | None = None
    """Torch CPU threads. None: ``OMP_NUM_THREADS`` when set, else the cores other jobs
    leave free, counted at the start and every 10 s of training
    (``tpmvs.recon.threads``; two threads on a 2-core box running two other jobs made
    ``fast`` steps 2.7× slower than one, ``benchmarks/results/scale.md``)."""
    checkpoint_minutes: float = 5.0
    """Wall minutes between checkpoints (also written at the end and on Ctrl-C)."""
    max_minutes: float | None = None
    """Stop training after this many wall minutes (then extract the mesh)."""
    tensorboard: bool = False
    """Write a TensorBoard log under ``OUT/tb`` (needs ``tensorboard``)."""
    progress: bool = True
    """Show a tqdm progress bar."""
    log_every: int = 10
    """Iterations between log records."""
    max_rollbacks: int = 20
    """NaN guard: give up after this many roll-backs to the last good state."""

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (tuples become lists)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise :class:`InputError`."""
        return _build(cls, d, "config")

    def replace(self, **changes: Any) -> TrainConfig:
        """Copy with top-level fields changed (``field.width=...`` style not needed)."""
        return dataclasses.replace(copy.deepcopy(self), **changes)


def _build(cls, d: dict[str, Any], where: str):
    if not isinstance(d, dict):
        raise InputError(where, f"expected a mapping, got {type(d).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - set(fields))
    if unknown:
        raise InputError(where, f"unknown option(s) {unknown}; known: {sorted(fields)}")
    kw = {}
    hints = typing.get_type_hints(cls)
    for name, value in d.items():
        default = getattr(cls(), name)
        if dataclasses.is_dataclass(default):
            value = _build(type(default), value, f"{where}.{name}")
        else:
            value = _typed(value, hints[name], f"{where}.{name}")
        kw[name] = value
    return cls(**kw)


def _typed(value: Any, hint: Any, where: str) -> Any:
    """``value`` checked against the field's annotation (int, float, str, bool,
    ``X | None``, ``tuple[int, ...]``, ``dict``); ints are accepted as floats."""
    args = typing.get_args(hint)
    if type(None) in args:
        if value is None:
            return None
        hint = next(a for a in args if a is not type(None))
    origin = typing.get_origin(hint) or hint
    ok = {
        bool: lambda v: isinstance(v, bool),
        int: lambda v: isinstance(v, int) and not isinstance(v, bool),
        float: lambda v: (
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        ),
        str: lambda v: isinstance(v, str),
        dict: lambda v: isinstance(v, dict),
        tuple: lambda v: (
            isinstance(v, (list, tuple))
            and all(isinstance(x, int) and not isinstance(x, bool) for x in v)
        ),
    }.get(origin)
    if ok is None or ok(value):
        return tuple(value) if origin is tuple else float(value) if origin is float else value
    want = {
        bool: "true or false",
        int: "an integer",
        float: "a finite number",
        str: "a string",
        dict: "a mapping",
        tuple: "a list of integers",
    }[origin]
    raise InputError(where, f"must be {want}, got {value!r}"[:300])


_SMALL = TrainConfig(
    field=FieldConfig(width=64, n_freqs=6),
    epochs=20,
    steps_per_epoch=20,
    batch_pixels=512,
    pixel_sampling="mask",
    sample_domain="sphere",
    lr=3e-3,
    lr_final_factor=0.1,
    silhouette_every=10,
    alpha_every=10,
    eikonal_points=256,
    trace=TraceConfig(n_steps=24, n_samples=48, n_secant=6),
    vis=VisibilityConfig(n_steps=16),
    mesh_resolution=128,
)

_FAST = TrainConfig(  # what each option buys: benchmarks/results/fast.md
    field=FieldConfig(
        kind="grid",
        init_radius=0.6,
        grid_options={"n_levels": 5, "base_res": 16, "max_res": 128, "hidden": 64, "c2f_every": 60},
    ),
    epochs=24,  # 480 steps (benchmarks/results/fast.md)
    steps_per_epoch=20,
    batch_pixels=2048,
    pixel_sampling="mask",
    mask_fraction=0.75,
    sample_domain="sphere",
    lr=5e-3,
    lr_final_factor=0.1,
    silhouette_decay=1.0,  # λ₁ stays 50: decaying it let spot's surface drift outwards
    silhouette_every=8,
    alpha_every=8,
    eikonal_points=1024,
    surface_points="detached",  # IDR's moving points inflated spot by 0.5 % of the diagonal
    visibility="depth",
    depth_every=25,
    tsc_weighting="reliability",
    phase="pixel",  # cold objects, temperature gradients; warm ones unchanged (phase.md)
    # depth from the DoLP empties the rays to the surface: the bottle's neck, grooves (suite.md)
    lambda_carve=200.0,
    carve_margin_px=2.0,  # 5 px left finned's gaps half filled (0.62x with 2, suite.md)
    carve_occluded_deg=20.0,  # a wall in front of a point in some views: finned 0.33x (suite.md)
    carve_mask_level=0.01,  # a limb is not free space: two-ring sphere 0.30x (suite.md)
    carve_min_sep_deg=10.0,  # 48 views keep 24's baseline: finned 0.57x; 24 views as before
    # and pulls the surface onto the fused points for the first 40-60 % of the steps
    lambda_points=0.1,
    points_until=0.6,
    points_fade=0.2,
    carve_ref_points=6000,  # the warm spot's count, where the weights were chosen
    silhouette_components=True,  # a thin part the field cut from the body stays (suite.md)
    mesh_hull_px=1.0,  # no sheet outside the masks: spindle seed 1 0.39x, none worse (suite.md)
    trace=TraceConfig(n_steps=24, n_samples=32, n_secant=6),
    vis=VisibilityConfig(n_steps=16),
    mesh_resolution=256,
    max_minutes=None,  # 3-4 CPU minutes; a wall cap would make results load-dependent
)

PRESETS: dict[str, TrainConfig] = {
    "small": _SMALL,
    "fast": _FAST,
    # SPEC §4 in MVAS's framework: an epoch is one pass over the masks grown by 31 px
    "paper": TrainConfig(sample_domain="band", mesh_resolution=512),
}
"""Named presets; :func:`preset` returns a private copy."""


def preset(name: str) -> TrainConfig:
    """A fresh copy of ``PRESETS[name]``.

    Raises:
        InputError: for an unknown preset name.
    """
    if name not in PRESETS:
        raise InputError("preset", f"unknown preset {name!r}; use one of {sorted(PRESETS)}")
    return copy.deepcopy(PRESETS[name])


def parse_overrides(items: list[str]) -> dict:
    """``["lr=1e-4", "field.width=256"]`` → ``{"lr": 1e-4, "field": {"width": 256}}``.

    Values are read as JSON (numbers, ``true``, ``null``, lists); anything else is
    a string. Unknown keys are reported by :meth:`TrainConfig.from_dict`.
    """
    out: dict = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise InputError("--set", f"expected KEY=VALUE, got {item!r}")
        try:
            value = json.loads(text)
        except (ValueError, RecursionError):  # not JSON (or absurdly nested): a string
            value = text
        *path, last = key.strip().split(".")
        node = out
        for part in path:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise InputError("--set", f"{key!r} conflicts with an earlier --set")
        node[last] = value
    return out


def merge_dicts(base: dict, over: dict) -> dict:
    """``base`` with ``over`` laid on top, nested mappings merged key by key."""
    out = dict(base)
    for k, v in over.items():
        nested = isinstance(v, dict) and isinstance(base.get(k), dict)
        out[k] = merge_dicts(base[k], v) if nested else v
    return out


def with_overrides(cfg: TrainConfig, items: list[str]) -> TrainConfig:
    """``cfg`` with ``KEY=VALUE`` overrides (``tpmvs reconstruct --set``) applied.

    Raises:
        InputError: for a malformed item or an unknown key.
    """
    return TrainConfig.from_dict(merge_dicts(cfg.to_dict(), parse_overrides(items)))
