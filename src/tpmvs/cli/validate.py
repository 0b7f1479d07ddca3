"""``tpmvs validate SCENE``: check a scene folder and print what is wrong."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "validate",
        help="check a scene folder and print what is wrong",
        description=(
            "Check a tpmvs-scene/1 folder (or an MVAS data folder): scene.json, "
            "cameras, images, masks and ground truth. Prints one line per problem "
            "(file: fault) and a summary; exits 1 if there is any error."
        ),
    )
    p.add_argument("scene", type=Path, metavar="SCENE", help="the scene folder")
    p.add_argument("-q", "--quiet", action="store_true", help="print errors only, no warnings")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tpmvs.data import validate_scene
    from tpmvs.data.problems import ERROR

    problems = validate_scene(args.scene)
    errors = [p for p in problems if p.severity == ERROR]
    for p in problems:
        if p.severity == ERROR or not args.quiet:
            print(f"{p.path}: {p.severity}: {p.fault}")
    n_warn = len(problems) - len(errors)
    if errors:
        print(f"{args.scene}: INVALID, {len(errors)} error(s), {n_warn} warning(s)")
        return 1
    print(f"{args.scene}: OK{_summary(args.scene)} ({n_warn} warning(s))")
    return 0


KIND = "polarizer_angles"  # the default kind of scene.json


def _summary(scene: Path) -> str:
    """``", thermal: 24 views 320x256 polarizer_angles"`` from scene.json, if any."""
    from tpmvs._safe_json import read_json
    from tpmvs.errors import SceneError

    try:
        mods = read_json(scene / "scene.json")["modalities"]
        parts = [
            f"{n}: {m['views']} views {m['width']}x{m['height']} {m.get('kind', KIND)}"
            for n, m in mods.items()
        ]
    except (SceneError, KeyError, TypeError, AttributeError):
        return ""
    return ", " + "; ".join(parts)
