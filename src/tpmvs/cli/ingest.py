"""``tpmvs ingest CAPTURE SCENE``: raw capture folder -> tpmvs-scene/1 folder."""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "ingest",
        help="turn a capture folder (raw frames, calibration, markers) into a scene folder",
        description=(
            "Average the frames at each polarizer angle, subtract shutter offsets, "
            "divide by the flat field, correct the polarizer extinction ratio, "
            "demosaic polarization-camera frames, undistort, compute masks, pose "
            "every view from the ArUco markers on the turntable and write a "
            "tpmvs-scene/1 folder with a summary of reprojection errors and an AoLP "
            "contact sheet (SCENE/capture/). Calibrates first if CAPTURE has no "
            "calibration.json. See docs/capture.md."
        ),
    )
    p.add_argument("capture", type=Path, metavar="CAPTURE", help="the capture folder")
    p.add_argument("scene", type=Path, metavar="SCENE", help="the scene folder to write")
    p.add_argument("--force", action="store_true", help="replace an existing SCENE")
    p.add_argument(
        "--recalibrate", action="store_true", help="calibrate even if calibration.json exists"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tpmvs.capture.ingest import ingest_capture
    from tpmvs.cli.calibrate import format_calibration

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        report = ingest_capture(args.capture, args.scene, args.force, args.recalibrate)
    for w in caught:
        print(f"warning: {w.message}")
    for line in format_calibration(report.calibration):
        print(line)
    if report.turntable:
        tt = report.turntable
        angles = ", ".join(f"{a:.2f}" for a in tt["angles_deg"])
        print(f"turntable: angles [{angles}] deg")
        print(f"  marker RMS {tt['rms_px']:.3f} px (one-axis fit), {tt['pnp_rms_px']:.3f} px (PnP)")
    for name, px in report.mask_pixels.items():
        print(f"{name}: {len(px)} view(s), mask pixels min {min(px)} max {max(px)}")
        print("  " + format_mask_edges(report.mask_edges.get(name, {})))
    print(f"AoLP contact sheet: {report.contact_sheet}")
    print(f"wrote {report.scene}")
    return 0


def format_mask_edges(e: dict) -> str:
    """One line on how the masks' edges were decided (``IngestReport.mask_edges``)."""
    if not e:
        return "mask edges: not recorded"
    line = f"mask edges by coverage (emission DoLP) in {e['by_coverage']} of {e['views']} view(s)"
    if "eta_median" in e:
        lo, hi = e["eta_range"]
        line += f", fitted eta {e['eta_median']:.2f} ({lo:.2f}-{hi:.2f})"
    why = e["not_why"]
    if why:
        line += "; the others: " + ", ".join(f"{k} ({v})" for k, v in sorted(why.items()))
        if set(why) - {"user mask"}:
            line += ": the cut in s0" + (" where no mask was given" if "user mask" in why else "")
    return line
