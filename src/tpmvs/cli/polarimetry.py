"""``tpmvs polarimetry RAW_OR_IMAGES... --out DIR``: Stokes, AoLP and DoLP maps.

One input file is a raw 2×2 polarization mosaic (demosaiced with ``--layout``);
three or more are images behind a polarizer at ``--angles``. Writes ``s0.png``
(16-bit, linear from its minimum to its maximum, both printed), ``aolp.png``
(hue), ``dolp.png`` (grey), ``aolp_dolp.png`` (hue = AoLP, value = DoLP),
``legend.png`` (the key of both, with the DoLP scale), optionally ``mask.png``,
and ``stokes.npz`` (``stokes`` (H, W, 3) float32, ``angles_deg``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from tpmvs._atomic import atomic_save_npz
from tpmvs.errors import InputError, SceneError
from tpmvs.polarimetry import (
    aolp,
    aolp_dolp_to_rgb,
    aolp_to_rgb,
    demosaic,
    dolp,
    dolp_scale,
    dolp_to_rgb,
    save_png,
    stokes_from_polarizer_images,
    thermal_mask,
)
from tpmvs.polarimetry.legend import polarization_legend
from tpmvs.polarimetry.mask import DEFAULT_LEVEL, EDGE_COVERAGE


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "polarimetry",
        help="AoLP/DoLP/s0 maps and Stokes from a raw mosaic or polarizer images",
        description=(
            "Compute linear Stokes vectors, AoLP and DoLP from one raw division-of-focal-"
            "plane mosaic (e.g. Sony IMX250MZR) or from 3+ images taken behind a polarizer "
            "at known angles (measured from the image +u axis towards +v), and write "
            "colour maps and a .npz of the Stokes images."
        ),
    )
    p.add_argument(
        "inputs",
        metavar="RAW_OR_IMAGES",
        nargs="+",
        type=Path,
        help="one raw mosaic, or one image per polarizer angle (PNG, TIFF, NPY)",
    )
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument(
        "--angles",
        type=float,
        nargs="+",
        metavar="DEG",
        default=None,
        help="polarizer angle of each image, degrees (default 0 45 90 135 for 4)",
    )
    p.add_argument(
        "--layout",
        type=float,
        nargs=4,
        metavar=("R0C0", "R0C1", "R1C0", "R1C1"),
        default=(90, 45, 135, 0),
        help="2x2 mosaic angles in degrees, row-major (default: 90 45 135 0, the Sony IMX250MZR)",
    )
    p.add_argument(
        "--method",
        choices=("centred", "superpixel", "bilinear"),
        default="centred",
        help="demosaicing of a raw mosaic: 2x2 super-pixels at half resolution with every "
        "angle interpolated to the block centre (centred), the same with each angle "
        "where it was sampled (superpixel), or bilinear at full resolution (default: "
        "centred)",
    )
    p.add_argument(
        "--extinction-ratio",
        type=float,
        default=None,
        help="polarizer T_max/T_min (default: ideal polarizer)",
    )
    p.add_argument(
        "--dolp-max",
        type=float,
        default=None,
        help="DoLP drawn at full brightness (default: its 99th percentile, inside --mask if given)",
    )
    p.add_argument(
        "--mask",
        choices=("none", "hot", "cold"),
        default="none",
        help="object mask (tpmvs.polarimetry.thermal_mask: a cut in s0 at --mask-level of the "
        "way from the background's level to the object's, whose edge pixels are then kept "
        "where the object covers at least 45%% of them, read from their emission DoLP; not "
        "for one raw mosaic, whose demosaicing makes false polarization at edges): "
        "object hotter or colder than background; writes mask.png, and mask_edge.png "
        "showing what the edge rule changed (default: none)",
    )
    p.add_argument(
        "--mask-level",
        type=float,
        default=DEFAULT_LEVEL,
        help=f"where --mask cuts between background (0) and object (1) (default: "
        f"{DEFAULT_LEVEL:g}, for an object that darkens at its edge; 0.5 for one as bright at "
        "its edge as in its middle); capture.json's <camera>.mask_level does the same for "
        "tpmvs ingest",
    )
    p.set_defaults(func=run)


def read_image(path: Path) -> np.ndarray:
    """A single-channel image as float64 ``(H, W)``; ``SceneError`` names the file."""
    if not path.is_file():
        raise SceneError(path, "no such file")
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            img = np.load(path, allow_pickle=False)
        elif suffix in (".tif", ".tiff"):
            import tifffile

            img = tifffile.imread(path)
        else:
            import cv2

            img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    except Exception as e:  # any reader failure is a bad file
        raise SceneError(path, f"cannot read image: {e}") from e
    if img is None:
        raise SceneError(path, "cannot read image (unknown or corrupt format)")
    img = np.squeeze(np.asarray(img))
    if img.ndim != 2:
        raise SceneError(path, f"expected a single-channel image, got shape {img.shape}")
    img = img.astype(np.float64)
    if not np.all(np.isfinite(img)):
        raise SceneError(path, f"has {int((~np.isfinite(img)).sum())} non-finite pixel(s)")
    return img


def _load(args: argparse.Namespace) -> tuple[np.ndarray, np.ndarray]:
    if len(args.inputs) == 1:
        if args.angles is not None:
            raise InputError("--angles", "is for several images; one input is a raw mosaic")
        layout = (tuple(args.layout[:2]), tuple(args.layout[2:]))
        raw = read_image(args.inputs[0])
        if raw.shape[0] % 2 or raw.shape[1] % 2:
            raise SceneError(
                args.inputs[0],
                f"a raw 2x2 mosaic needs an even height and width, got {raw.shape[1]}x"
                f"{raw.shape[0]} (W x H); for one image per angle give 3 or more files",
            )
        d = demosaic(raw, layout, method=args.method)
        return d.images, d.angles_rad
    angles = args.angles
    if angles is None:
        if len(args.inputs) != 4:
            raise InputError("--angles", f"needed for {len(args.inputs)} images")
        angles = [0.0, 45.0, 90.0, 135.0]
    if len(angles) != len(args.inputs):
        raise InputError("--angles", f"{len(angles)} angles for {len(args.inputs)} images")
    images = [read_image(p) for p in args.inputs]
    for p, im in zip(args.inputs[1:], images[1:]):
        if im.shape != images[0].shape:
            raise SceneError(
                p, f"size {im.shape} differs from {args.inputs[0]}'s {images[0].shape}"
            )
    return np.stack(images, axis=-1), np.deg2rad(angles)


def _check_args(args: argparse.Namespace) -> None:
    if not 0 < args.mask_level < 1:
        raise InputError("--mask-level", f"must lie in (0, 1), got {args.mask_level:g}")
    if args.dolp_max is not None and not 0 < args.dolp_max <= 1:
        raise InputError("--dolp-max", f"must be a DoLP in (0, 1], got {args.dolp_max}")
    if args.out.exists() and not args.out.is_dir():
        raise SceneError(args.out, "exists and is not a folder; --out names the output folder")


def run(args: argparse.Namespace) -> int:
    _check_args(args)
    images, angles = _load(args)
    s = stokes_from_polarizer_images(images, angles, args.extinction_ratio)
    a, d = aolp(s), dolp(s)
    hot = args.mask == "hot"
    # one raw mosaic: demosaicing makes false polarization at edges, so the cut alone
    img = s if len(args.inputs) > 1 else s[..., 0]
    mask = fit = None
    if args.mask != "none":
        mask, fit = thermal_mask(img, hot, level=args.mask_level, return_fit=True)
    if mask is not None and not mask.any():
        other = "cold" if args.mask == "hot" else "hot"
        raise InputError(
            "--mask", f"no {args.mask} object found in s0 (uniform image?); try {other} or none"
        )
    h, w = s.shape[:2]
    sel = mask if mask is not None else np.ones((h, w), bool)
    # one DoLP scale for both maps and the legend, taken on the object where masked
    vmax = dolp_scale(d[sel], args.dolp_max)
    out = args.out
    # a warm object sits on a background of similar radiance: stretch min..max
    lo, hi = float(s[..., 0].min()), float(s[..., 0].max())
    save_png(out / "s0.png", (s[..., 0] - lo) / (hi - lo) if hi > lo else 0 * s[..., 0], bits=16)
    save_png(out / "aolp.png", aolp_to_rgb(a, mask))
    save_png(out / "dolp.png", dolp_to_rgb(d, vmax, mask))
    save_png(out / "aolp_dolp.png", aolp_dolp_to_rgb(a, d, vmax, mask))
    save_png(out / "legend.png", polarization_legend(vmax))
    extra = {}
    if mask is not None:
        save_png(out / "mask.png", mask.astype(np.uint8) * 255)
        extra["mask"] = mask
        if fit.by_coverage:  # what deciding the edge by coverage changed against the cut
            cut = thermal_mask(s[..., 0], hot, level=args.mask_level)
            save_png(out / "mask_edge.png", mask_edge_rgb(mask, cut))
    atomic_save_npz(
        out / "stokes.npz", stokes=s.astype(np.float32), angles_deg=np.rad2deg(angles), **extra
    )
    print(
        f"{len(angles)} polarizer images of {w}x{h} -> {out}/"
        "{s0,aolp,dolp,aolp_dolp,legend}.png, stokes.npz"
    )
    print(f"s0.png: 0 = s0 {lo:.6g}, 65535 = s0 {hi:.6g} (linear)")
    print(
        f"median DoLP {np.median(d[sel]):.4f}, median s0 {np.median(s[..., 0][sel]):.4g}; "
        f"DoLP {vmax:.3g} is drawn at full brightness (--dolp-max)"
    )
    if fit is not None:
        how = (
            f"edge pixels kept where at least {EDGE_COVERAGE:.0%} covered, read from the "
            f"emission DoLP (fitted eta {fit.eta:.2f})"
            if fit.by_coverage
            else "the cut in s0 alone ("
            + (
                "one raw mosaic: its demosaicing makes false polarization at edges"
                if fit.reason == "s0 only"
                else fit.reason
            )
            + ")"
        )
        print(f"mask.png: {int(mask.sum())} pixels; {how}")
        if fit.by_coverage:
            print(
                "mask_edge.png: grey the mask, green the pixels the edge rule added to the "
                "cut in s0, red those it took away"
            )
    return 0


def mask_edge_rgb(mask: np.ndarray, cut: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` uint8: ``mask`` grey, pixels in ``mask`` but not in ``cut`` green,
    pixels in ``cut`` but not in ``mask`` red, the rest black."""
    rgb = np.zeros((*mask.shape, 3), np.uint8)
    rgb[mask & cut] = (160, 160, 160)
    rgb[mask & ~cut] = (40, 220, 40)
    rgb[cut & ~mask] = (230, 40, 40)
    return rgb
