"""``tpmvs simulate MESH_OR_BUILTIN OUT``: write a simulated scene folder."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from tpmvs.errors import InputError, SceneError
from tpmvs.simulate.config import (
    NAMED_ETAS,
    Sensor,
    SimConfig,
    camera_body,
    hot_neighbour,
    hot_point_source,
    operator,
)
from tpmvs.simulate.objects import BUILTINS

DEFAULTS = SimConfig()


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="simulate a multi-view thermal polarization capture of a mesh",
        description=(
            "Render a turntable capture of a mesh file or a built-in object with a "
            "simulated FLIR Boson 320 behind a rotating polarizer (0/45/90/135 deg): "
            "Kirchhoff emission at the object temperature plus the reflection of a "
            "uniform environment, temporal noise from the NETD. Writes a tpmvs-scene/1 "
            "folder with cameras, images, masks and ground truth (gt/mesh.ply, normals)."
        ),
    )
    p.add_argument(
        "mesh",
        metavar="MESH_OR_BUILTIN",
        help=f"a mesh file (OBJ/PLY/STL, y-up unless --up z) or a built-in: {', '.join(BUILTINS)}",
    )
    p.add_argument(
        "out",
        metavar="OUT",
        help="scene folder to write (a previous simulated scene there is replaced; "
        "any other scene only with --force)",
    )
    g = p.add_argument_group("object and cameras")
    g.add_argument(
        "--size",
        type=float,
        default=0.15,
        help="object bounding-box diagonal, metres (default: %(default)s)",
    )
    g.add_argument(
        "--up",
        choices=("y", "z"),
        default="y",
        help="up axis of a mesh file (default: %(default)s)",
    )
    g.add_argument(
        "--max-edge-px",
        type=float,
        default=2.0,
        help="a mesh whose median edge is longer than this (pixels at the default camera) "
        "is Loop-subdivided first, so that the smooth normals it is shaded with fit its "
        "geometry; 0 keeps the mesh as it is (default: %(default)s)",
    )
    g.add_argument(
        "--views", type=int, default=DEFAULTS.n_views, help="turntable views (default: %(default)s)"
    )
    g.add_argument(
        "--elevation",
        type=float,
        default=DEFAULTS.elevation_deg,
        help="camera elevation, degrees (default: %(default)s)",
    )
    g.add_argument(
        "--elevations",
        type=float,
        nargs="+",
        default=None,
        metavar="DEG",
        help="several camera rings, e.g. --elevations 20 -10: the --views are split over "
        "them, each ring staggered in azimuth (replaces --elevation)",
    )
    g.add_argument(
        "--distance",
        type=float,
        default=None,
        help="camera distance, metres (default: the object fills ~70%% of the frame)",
    )
    g.add_argument(
        "--resolution",
        type=int,
        nargs=2,
        metavar=("W", "H"),
        default=None,
        help="image size; the focal length scales with the width (default 320 256)",
    )
    g = p.add_argument_group("thermal physics")
    g.add_argument(
        "--t-object",
        type=float,
        default=DEFAULTS.t_object_K,
        help="object temperature, K (default: %(default)s)",
    )
    g.add_argument(
        "--t-env",
        type=float,
        default=DEFAULTS.t_env_K,
        help="environment temperature, K (default: %(default)s)",
    )
    g.add_argument(
        "--eta",
        type=parse_eta,
        nargs="+",
        default=[1.5],
        help="LWIR refractive index: one value, or one per part (tumbler: body lid); a number "
        "> 1 (a dielectric), a complex n+kj for a metal (e.g. 31.3+104.1j) or the name "
        "'aluminium' (default 1.5)",
    )
    g.add_argument(
        "--depolarization",
        type=float,
        nargs="+",
        default=[0.0],
        metavar="D",
        help="rough surface: fraction in [0, 1] of the linear polarization it loses, one value "
        "or one per part (0: smooth, the default; 1: no polarization at all)",
    )
    g.add_argument(
        "--gradient",
        type=float,
        nargs=2,
        metavar=("T_BOTTOM", "T_TOP"),
        default=None,
        help="object temperature varying with height, K: T_BOTTOM at its base, T_TOP at its "
        "top (linear unless --heated-base); replaces --t-object on the surface",
    )
    g.add_argument(
        "--heated-base",
        type=float,
        default=None,
        metavar="DECAY",
        help="with --gradient: the profile of an object standing on a heater, the temperature "
        "falling exponentially from the base over DECAY (a fraction of the height, e.g. 0.3)",
    )
    g.add_argument(
        "--hot-spot",
        type=float,
        default=None,
        metavar="T_PEAK",
        help="a hot spot of T_PEAK K on the object (the rest at --t-object), centred on the "
        "side the first camera sees, at mid-height",
    )
    g.add_argument(
        "--hot-spot-radius",
        type=float,
        default=None,
        metavar="R",
        help="radius of --hot-spot, metres (default: a quarter of --size)",
    )
    g.add_argument(
        "--hot-point",
        action="store_true",
        help="add a small 373 K source above the object (a lamp), reflected by it",
    )
    g.add_argument(
        "--hot-neighbour",
        action="store_true",
        help="add a 333 K sphere beside the object, reflected by it and seen (not masked)",
    )
    g.add_argument(
        "--operator",
        type=float,
        nargs="?",
        const=operator().t_K,
        default=None,
        metavar="T",
        help="add the person at the camera (a 0.3 m body at T K, default %(const)s, behind "
        "and to the right of the camera, moving with it), reflected by the object",
    )
    g.add_argument(
        "--camera-body",
        type=float,
        nargs="?",
        const=camera_body().t_K,
        default=None,
        metavar="T",
        help="add the camera's own warm housing (T K, default %(const)s) just behind the lens, "
        "reflected by the surfaces facing the camera",
    )
    g = p.add_argument_group("camera and noise")
    g.add_argument(
        "--netd",
        type=float,
        default=DEFAULTS.netd_K,
        help="NETD per frame, K (0: none) (default: %(default)s)",
    )
    g.add_argument(
        "--subpixels",
        type=int,
        default=DEFAULTS.subpixels,
        help="rays per pixel side: each pixel averages s x s rays, so that silhouette "
        "pixels mix object and room as a real lens's blur does (default: %(default)s)",
    )
    g.add_argument(
        "--average",
        type=int,
        default=1,
        help="frames averaged per polarizer angle (default: %(default)s)",
    )
    g.add_argument(
        "--extinction",
        type=float,
        default=None,
        help="polarizer extinction ratio (default: ideal polarizer)",
    )
    g.add_argument("--counts", action="store_true", help="write 14-bit counts instead of float32")
    g = p.add_argument_group("single-shot mosaic camera")
    g.add_argument(
        "--thermal-mosaic",
        action="store_true",
        help="a division-of-focal-plane camera (2x2 micro-polarizers, one frame per view) "
        "instead of the rotating polarizer: every sub-pixel sees its own point; "
        "--resolution is then the raw sensor (default 640 512, whose super-pixels give 320x256)",
    )
    g.add_argument(
        "--mosaic-layout",
        type=float,
        nargs=4,
        metavar=("A00", "A01", "A10", "A11"),
        default=None,
        help="polarizer angles (degrees) of each 2x2 super-pixel, row-major "
        "(default: 90 45 135 0, the Sony IMX250MZR order)",
    )
    g.add_argument(
        "--demosaic",
        choices=("superpixel", "centred", "bilinear"),
        default=None,
        help="centred: one pixel per 2x2 block (half resolution), every angle "
        "interpolated to the block centre (no false polarization from a radiance "
        "gradient); superpixel: the same pixels, each angle where it was sampled; "
        "bilinear: every angle interpolated to every pixel (default: centred)",
    )
    g.add_argument(
        "--seed",
        type=int,
        default=0,
        help="noise seed (same seed, same scene) (default: %(default)s)",
    )
    g = p.add_argument_group("visible (needs mitsuba)")
    g.add_argument("--visible", action="store_true", help="also render visible polarization views")
    g.add_argument(
        "--material",
        default=DEFAULTS.material,
        choices=("plastic", "glass", "conductor", "ceramic"),
        help="visible material (default: %(default)s)",
    )
    g.add_argument(
        "--spp",
        type=int,
        default=DEFAULTS.visible_spp,
        help="visible samples per pixel (default: %(default)s)",
    )
    p.add_argument(
        "--force", action="store_true", help="replace OUT even if it holds a scene not simulated"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def _check_out(out: Path, force: bool) -> None:
    """Refuse, before any rendering, to overwrite a real (ingested, hand-made) scene."""
    from tpmvs.data.writer import check_replaceable

    meta = out / "scene.json"
    check_replaceable(out)
    if force or not meta.is_file():
        return
    from tpmvs._safe_json import read_json

    try:
        simulated = "simulation" in read_json(meta)
    except SceneError:
        simulated = False
    if not simulated:
        raise SceneError(
            out,
            "holds a scene that tpmvs simulate did not write; pass --force to replace it",
        )


def parse_eta(text: str) -> float | complex:
    """``--eta`` value: a number, a complex ``n+kj`` or a material name (``aluminium``)."""
    if text.lower() in NAMED_ETAS:
        return NAMED_ETAS[text.lower()]
    try:
        value = complex(text.replace(" ", "").replace("i", "j"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a refractive index: give a number (1.5), a complex n+kj "
            f"(31.3+104.1j) or one of {', '.join(sorted(NAMED_ETAS))}"
        ) from None
    return value if value.imag != 0 else value.real


def _temperature_field(args: argparse.Namespace):
    """``SimConfig.temperature`` of ``--gradient``/``--heated-base``/``--hot-spot``."""
    from tpmvs.simulate.temperature import TemperatureField

    if args.gradient is not None and args.hot_spot is not None:
        raise InputError("--hot-spot", "cannot be combined with --gradient (choose one)")
    if args.heated_base is not None and args.gradient is None:
        raise InputError("--heated-base", "shapes a gradient: add --gradient T_BOTTOM T_TOP")
    if args.hot_spot_radius is not None and args.hot_spot is None:
        raise InputError("--hot-spot-radius", "sizes a hot spot: add --hot-spot T_PEAK")
    if args.gradient is not None:
        bottom, top = args.gradient
        if args.heated_base is None:
            return TemperatureField("gradient", t_bottom_K=bottom, t_top_K=top)
        return TemperatureField("gradient", bottom, top, "heated_base", args.heated_base)
    if args.hot_spot is not None:
        radius = args.hot_spot_radius
        return TemperatureField("hot_spot", t_peak_K=args.hot_spot, radius_m=radius)
    return None


def config_from_args(args: argparse.Namespace) -> SimConfig:
    """The :class:`SimConfig` that the options describe."""
    sensor = Sensor()
    resolution = args.resolution
    if resolution is None and args.thermal_mosaic:  # super-pixels of the default size
        resolution = (2 * sensor.width, 2 * sensor.height)
    if resolution is not None:
        w, h = resolution
        if w < 1 or h < 1:
            raise InputError("--resolution", f"W and H must be >= 1 pixel, got {w} {h}")
        sensor = Sensor(width=w, height=h, pitch_um=sensor.pitch_um * sensor.width / w)
    hot = []
    if args.hot_point:
        hot.append(hot_point_source(args.size))
    if args.hot_neighbour:
        hot.append(hot_neighbour(args.size))
    if args.operator is not None:
        hot.append(operator(args.operator))
    if args.camera_body is not None:
        hot.append(camera_body(args.camera_body))
    depol = args.depolarization
    return SimConfig(
        n_views=args.views,
        elevation_deg=args.elevation,
        elevations_deg=None if args.elevations is None else tuple(args.elevations),
        distance_m=args.distance,
        sensor=sensor,
        t_object_K=args.t_object,
        t_env_K=args.t_env,
        eta=args.eta[0] if len(args.eta) == 1 else tuple(args.eta),
        depolarization=depol[0] if len(depol) == 1 else tuple(depol),
        temperature=_temperature_field(args),
        hot_sources=tuple(hot),
        extinction_ratio=args.extinction,
        netd_K=args.netd,
        n_average=args.average,
        subpixels=args.subpixels,
        counts14=args.counts,
        seed=args.seed,
        visible=args.visible,
        material=args.material,
        visible_spp=args.spp,
        **_mosaic_options(args),
    )


def _mosaic_options(args: argparse.Namespace) -> dict:
    """``SimConfig`` fields of ``--thermal-mosaic``, ``--mosaic-layout``, ``--demosaic``."""
    if not args.thermal_mosaic:
        for opt, v in (("--mosaic-layout", args.mosaic_layout), ("--demosaic", args.demosaic)):
            if v is not None:
                raise InputError(opt, "describes the mosaic camera: add --thermal-mosaic")
        return {}
    out: dict = {"thermal_mosaic": True}
    if args.mosaic_layout is not None:
        from tpmvs.polarimetry.mosaic import parse_layout

        a = args.mosaic_layout
        out["mosaic_layout"] = parse_layout(((a[0], a[1]), (a[2], a[3])), "--mosaic-layout")
    if args.demosaic is not None:
        out["mosaic_demosaic"] = args.demosaic
    return out


def check_simulation_memory(out: Path, config: SimConfig) -> None:
    """Refuse, before rendering, a simulation whose scene would not fit in memory:
    the scene held at once (see ``data.reader.modality_bytes``) plus one view's
    ray-casting buffers (about 400 bytes a pixel), per modality."""
    from tpmvs._limits import check_memory
    from tpmvs.data.reader import modality_bytes

    w, h, n = config.sensor.width, config.sensor.height, config.n_views
    mods = 2 if config.visible else 1
    need = mods * (modality_bytes({}, n, h, w) + 400 * h * w)
    check_memory(out, need, f"simulating {n} views {w}x{h}")


def run(args: argparse.Namespace) -> int:
    from tpmvs._lock import folder_lock
    from tpmvs.simulate import load_object, simulate_scene

    if not math.isfinite(args.max_edge_px) or args.max_edge_px < 0:
        raise InputError("--max-edge-px", f"must be 0 or a positive number, got {args.max_edge_px}")
    config = config_from_args(args)
    check_simulation_memory(Path(args.out), config)
    with folder_lock(args.out):  # a second simulate into OUT is refused, not interleaved
        _check_out(Path(args.out), args.force)
        edge = None if args.max_edge_px == 0 else args.max_edge_px
        mesh = load_object(args.mesh, size_m=args.size, up=args.up, max_edge_px=edge)
        sub = mesh.metadata.get("subdivided_from")
        if sub and not args.quiet:
            print(
                f"note: {args.mesh} has {sub['faces']} faces, median edge "
                f"{sub['median_edge_px']:.1f} px at the default camera: Loop-subdivided to "
                f"{len(mesh.faces)} faces so that its smooth normals fit its geometry "
                "(--max-edge-px 0 keeps it as it is)"
            )
        scene = simulate_scene(
            mesh, args.out, config, progress=not args.quiet, object_name=str(args.mesh)
        )
    th, vis = scene.thermal, scene.visible
    also = "" if vis is None else f" and {vis.n_views} visible {vis.width}x{vis.height}"
    print(
        f"wrote {args.out}: {th.n_views} thermal views {th.width}x{th.height}{also}, "
        f"{int(th.masks.sum(axis=(1, 2)).mean())} thermal object pixels per view, "
        f"{scene.meta['simulation']['seconds']:.1f} s"
    )
    return 0
