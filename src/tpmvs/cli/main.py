"""``tpmvs`` entry point: one sub-command per module of this package.

Each command module ``tpmvs.cli.<name>`` defines ``register(subparsers)``, which
adds its parser (with help text) and sets ``func`` to a callable taking the
parsed ``argparse.Namespace`` and returning an exit code.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from tpmvs import __version__
from tpmvs.errors import TpmvsError

# Order here is the order in ``tpmvs --help``.
COMMANDS = (
    "demo",
    "simulate",
    "validate",
    "reconstruct",
    "evaluate",
    "thermography",
    "benchmark",
    "batch",
    "polarimetry",
    "calibrate",
    "ingest",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tpmvs",
        description=(
            "Thermal polarimetric multi-view stereo: reconstruct 3D shapes from "
            "multi-view LWIR polarization images (Kushida & Tanaka, ICCV 2025). "
            "Run `tpmvs demo` for a first look, or `tpmvs COMMAND --help`."
        ),
    )
    parser.add_argument("--version", action="version", version=f"tpmvs {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"tpmvs.cli.{name}")
        except ModuleNotFoundError as e:  # a command whose module is not written yet
            if e.name == f"tpmvs.cli.{name}":
                continue
            raise
        module.register(sub)
    return parser


def describe_os_error(e: OSError) -> str:
    """One line for an operating-system fault: the file, then what went wrong."""
    where = e.filename if e.filename is not None else ""
    what = e.strerror or str(e) or type(e).__name__
    return f"{where}: {what}" if where else what


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except TpmvsError as e:
        print(f"tpmvs {args.command}: error: {e}", file=sys.stderr)
        return 1
    except OSError as e:  # a full disk, a file-size limit, a folder made read-only meanwhile
        print(f"tpmvs {args.command}: error: {describe_os_error(e)}", file=sys.stderr)
        return 1
    except MemoryError:
        print(
            f"tpmvs {args.command}: error: out of memory (see docs/hardening.md for the bounds)",
            file=sys.stderr,
        )
        return 1
    except KeyboardInterrupt:
        print(f"tpmvs {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
