"""Assemble BENCHMARKS.md from ``benchmarks/results/*.md``.

Each topic keeps its own file next to the script that produced it; this copies
them under one title, one heading level down (code blocks left alone), after
``_head.md`` (machine, summary table).

    python benchmarks/assemble.py
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
ORDER = [
    "demo",
    "simulate",
    "visible",
    "scene-io",
    "recon",
    "fast",
    "compare",
    "capture",
    "suite",
    "masks",
    "phase",
    "materials",
    "mosaic",
    "thermography",
    "scale",
    "hardening",
]


def demote(text: str) -> str:
    """Add one ``#`` to every Markdown heading outside fenced code blocks."""
    out, fenced = [], False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
        elif not fenced and re.match(r"#+ ", line):
            line = "#" + line
        out.append(line)
    return "\n".join(out)


def main() -> int:
    parts = [(RESULTS / "_head.md").read_text().strip() + "\n"]
    missing = [n for n in ORDER if not (RESULTS / f"{n}.md").is_file()]
    if missing:
        print(f"assemble: no benchmarks/results/{{{','.join(missing)}}}.md", file=sys.stderr)
        return 1
    for name in ORDER:
        text = (RESULTS / f"{name}.md").read_text().replace("../../docs/figures/", "docs/figures/")
        parts.append(f"<!-- from benchmarks/results/{name}.md -->\n" + demote(text).strip() + "\n")
    target = ROOT / "BENCHMARKS.md"
    tmp = target.with_suffix(".md.tmp")
    tmp.write_text("\n\n".join(parts))
    tmp.replace(target)
    print(f"wrote {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
