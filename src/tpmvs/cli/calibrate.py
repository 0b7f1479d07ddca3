"""``tpmvs calibrate CAPTURE``: intrinsics of both cameras and the stereo extrinsics."""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path
from typing import Any

from tpmvs.errors import SceneError


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "calibrate",
        help="calibrate the thermal and visible cameras of a capture folder",
        description=(
            "Zhang calibration of each camera from calibration/<camera>/ board images "
            "(circle grids, thermal images inverted as needed, or checkerboards), then "
            "the stereo extrinsics x_thermal = R_s x_visible + t_s from "
            "calibration/stereo/ pairs. Prints reprojection errors and writes "
            "CAPTURE/calibration.json. See docs/capture.md."
        ),
    )
    p.add_argument("capture", type=Path, metavar="CAPTURE", help="the capture folder")
    p.add_argument(
        "--out", type=Path, default=None, help="output file (default CAPTURE/calibration.json)"
    )
    p.set_defaults(func=run)


def _short(path: str) -> str:
    p = Path(path)
    return f"{p.parent.name}/{p.name}" if p.parent.name else p.name


def format_calibration(cal: dict[str, Any]) -> list[str]:
    """Human-readable lines of a ``calibration.json`` dictionary."""
    import numpy as np

    lines = []
    for name in ("thermal", "visible"):
        c = cal.get(name)
        if c is None:
            continue
        K = np.asarray(c["K"])
        lines.append(
            f"{name}: {c['width']}x{c['height']}  fx={K[0, 0]:.2f} fy={K[1, 1]:.2f} "
            f"cx={K[0, 2]:.2f} cy={K[1, 2]:.2f}  dist={np.round(c['dist'], 5).tolist()}  "
            f"RMS {c['rms_px']:.3f} px over {len(c['per_image_rms_px'])} image(s)"
        )
        worst = sorted(c["per_image_rms_px"].items(), key=lambda kv: -kv[1])[:3]
        lines.append("  worst: " + ", ".join(f"{_short(k)} {v:.3f}px" for k, v in worst))
        if c["rejected"]:
            lines.append("  board not found in: " + ", ".join(c["rejected"]))
    s = cal.get("stereo")
    if s is not None:
        from scipy.spatial.transform import Rotation

        ang = np.rad2deg(Rotation.from_matrix(np.asarray(s["R_s"])).magnitude())
        t = np.asarray(s["t_s"]) * 1000
        lines.append(
            f"stereo (x_thermal = R_s x_visible + t_s): rotation {ang:.3f} deg, "
            f"t_s = {np.round(t, 2).tolist()} mm, RMS {s['rms_px']:.3f} px "
            f"over {len(s['per_pair_rms_px'])} pair(s)"
        )
        if s["rejected"]:
            lines.append("  board not found in both images of: " + ", ".join(s["rejected"]))
    return lines


def run(args: argparse.Namespace) -> int:
    from tpmvs.capture.layout import load_capture
    from tpmvs.capture.rig import calibrate_capture, calibration_to_dict, save_calibration

    capture = load_capture(args.capture)
    out = args.out or capture.root / "calibration.json"
    if out.is_dir():  # refuse before minutes of calibration, not after
        raise SceneError(out, "is a folder; --out names the file to write (calibration.json)")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rig = calibrate_capture(capture)
    for w in caught:
        print(f"warning: {w.message}")
    if out.is_file():  # keep the previous calibration rather than lose it
        import shutil

        shutil.copy2(out, out.with_name(out.name + ".bak"))
        print(f"kept the previous {out.name} as {out.name}.bak")
    save_calibration(out, rig)
    for line in format_calibration(calibration_to_dict(rig)):
        print(line)
    print(f"wrote {out}")
    return 0
