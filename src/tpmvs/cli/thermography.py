"""``tpmvs thermography OUT SCENE``: temperature and refractive index on a run's mesh."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "thermography",
        help="temperature and refractive index per vertex of OUT/mesh.ply (3D thermography)",
        description=(
            "After a reconstruction: for every vertex of OUT/mesh.ply, find the views "
            "that see it, its zenith angle and the observed Stokes in each, and fit its "
            "temperature and LWIR refractive index jointly (Kirchhoff emission plus the "
            "reflected environment, whose radiance comes from the background pixels), "
            "with a one-sigma uncertainty. Writes OUT/thermography/: mesh.ply with the "
            "per-vertex properties temperature_K, temperature_std_K, eta, eta_std, "
            "temperature_naive_K and n_views, mesh_colored.ply, temperature.png, "
            "temperature_naive.png (a 2D camera's constant-emissivity answer), eta.png "
            "and summary.json. Without a radiometric calibration (scene in counts with "
            "no 'radiometry' entry and no --radiometry) only eta and a relative "
            "temperature are meaningful; the summary says so."
        ),
    )
    p.add_argument("out", type=Path, metavar="OUT", help="reconstruction folder with mesh.ply")
    p.add_argument("scene", type=Path, metavar="SCENE", help="the scene it was reconstructed from")
    p.add_argument(
        "--mesh",
        type=Path,
        default=None,
        help="measure this mesh instead of OUT/mesh.ply (e.g. SCENE/gt/mesh.ply)",
    )
    p.add_argument(
        "--to",
        type=Path,
        default=None,
        metavar="DIR",
        help="write the outputs here instead of OUT/thermography",
    )
    p.add_argument(
        "--radiometry",
        type=float,
        nargs=2,
        default=None,
        metavar=("GAIN", "OFFSET"),
        help="map each loaded polarizer image to band radiance, L = GAIN * value + "
        "OFFSET (W m^-2 sr^-1); overrides the scene's",
    )
    p.add_argument(
        "--smooth-eta",
        type=float,
        default=0.01,
        metavar="D",
        help="prior std of the eta difference across a mesh edge; 0 = none (0.01)",
    )
    p.add_argument(
        "--smooth-t",
        type=float,
        default=0.5,
        metavar="K",
        help="prior std of the temperature difference across a mesh edge, kelvin; 0 = none (0.5)",
    )
    p.add_argument(
        "--node-px",
        type=float,
        default=1.5,
        metavar="PX",
        help="group mesh vertices into one unknown per cell of this many pixel footprints "
        "(the images resolve no finer); 0 = one unknown per vertex (1.5)",
    )
    p.add_argument(
        "--sampling",
        choices=("pixel", "vertex"),
        default="pixel",
        help="pixel: every mask pixel's ray hit on the mesh is an observation (default); "
        "vertex: every visible vertex, Stokes interpolated at its projection",
    )
    p.add_argument(
        "--normal-std",
        type=float,
        default=None,
        metavar="DEG",
        help="zenith uncertainty of the mesh normals, degrees (default: measured "
        "from the AoLP against the mesh)",
    )
    p.add_argument(
        "--theta-max",
        type=float,
        default=85.0,
        metavar="DEG",
        help="ignore views more grazing than this zenith angle (85)",
    )
    p.add_argument(
        "--naive-emissivity",
        type=float,
        default=0.96,
        metavar="EPS",
        help="emissivity of the naive 2D answer shown beside the result (0.96)",
    )
    p.add_argument(
        "--no-self-reflection",
        action="store_true",
        help="do not model the object's reflection of itself in concavities",
    )
    p.add_argument("--no-renders", action="store_true", help="skip the PNG renders")
    p.add_argument(
        "--evaluate",
        action="store_true",
        help="also compare with SCENE/gt (temperature and eta error) when it has them; "
        "writes thermography/metrics.json and error renders",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tpmvs.errors import InputError
    from tpmvs.thermography import ThermographyConfig, run_thermography

    for name, val, lo in (
        ("--smooth-eta", args.smooth_eta, 0.0),
        ("--smooth-t", args.smooth_t, 0.0),
        ("--node-px", args.node_px, 0.0),
    ):
        if not val >= lo:
            raise InputError(name, f"must be >= 0, got {val}")
    if not 0 < args.theta_max <= 90:
        raise InputError("--theta-max", f"must be in (0, 90] degrees, got {args.theta_max}")
    if not 0 < args.naive_emissivity <= 1:
        raise InputError("--naive-emissivity", f"must be in (0, 1], got {args.naive_emissivity}")
    if args.normal_std is not None and not args.normal_std >= 0:
        raise InputError("--normal-std", f"must be >= 0 degrees, got {args.normal_std}")
    if args.radiometry is not None and not args.radiometry[0] > 0:
        raise InputError("--radiometry", f"GAIN must be > 0, got {args.radiometry[0]}")
    cfg = ThermographyConfig(
        smooth_eta=args.smooth_eta or None,
        smooth_T_K=args.smooth_t or None,
        normal_std_deg=args.normal_std,
        theta_max_deg=args.theta_max,
        naive_emissivity=args.naive_emissivity,
        self_reflection=not args.no_self_reflection,
        node_px=args.node_px,
        sampling=args.sampling,
    )
    out = args.to if args.to is not None else Path(args.out) / "thermography"
    s = run_thermography(
        args.out,
        args.scene,
        cfg,
        mesh_path=args.mesh,
        out_dir=out,
        radiometry=tuple(args.radiometry) if args.radiometry else None,
        renders=not args.no_renders,
    )
    T, Tn, eta = s["temperature_K"], s["temperature_naive_K"], s["eta"]
    if T:
        print(
            f"temperature {T['min']:.2f} / {T['mean']:.2f} / {T['max']:.2f} K (min/mean/max), "
            f"median uncertainty {s['temperature_std_K'].get('median', float('nan')):.3f} K; "
            f"naive 2D answer mean {Tn.get('mean', float('nan')):.2f} K"
        )
    if eta:
        regions = ", ".join(
            f"{r['eta_weighted_mean']:.3f} ({100 * r['share']:.0f}%)" for r in s["eta_regions"]
        )
        print(
            f"eta median {eta['median']:.3f} (p5 {eta['p5']:.3f}, p95 {eta['p95']:.3f}); "
            f"regions: {regions}"
        )
    if not s["absolute"]:
        print(f"note: {s['note']}")
    if args.evaluate:
        from tpmvs.evaluate.thermography import evaluate_thermography

        m = evaluate_thermography(
            out, args.scene, mesh_path=args.mesh or Path(args.out) / "mesh.ply"
        )
        if m is None:
            print("evaluate: the scene has no temperature ground truth")
        else:
            print(
                f"evaluate: mean |T error| {m['corrected']['mae_K']:.3f} K corrected, "
                f"{m['naive']['mae_K']:.3f} K naive; at theta > 60 deg "
                f"{m['corrected']['silhouette_mae_K']:.3f} K vs "
                f"{m['naive']['silhouette_mae_K']:.3f} K"
            )
    print(f"wrote {out}")
    return 0
