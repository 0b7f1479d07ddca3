"""Several runs of the shape suite side by side, with ratios to the first.

Each RUN is a ``bench_suite.py --out`` folder (``<object>/row.json`` per object), given
as ``LABEL=FOLDER``. Prints one Markdown table: per object, the observed-surface
Chamfer (% of the diagonal), the mean normal error and the coverage of every run, and
each later run's ratios (observed Chamfer, normal error) to the first. Objects missing
from a run show a dash. A last row gives each ratio's geometric mean over the objects
both runs have, with their count: one object's ratio moves by 5-25 % from one seed to
the next (``benchmarks/results/suite.md``, eleventh session), the mean of 13 by less.
Example (``benchmarks/results/suite.md``)::

    python benchmarks/suite_compare.py fast=/tmp/s/base \\
        comp=/tmp/s/base_comp r075=/tmp/s/r075 --objects spot vase bottle
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_suite import all_objects


def _row(folder: Path, name: str) -> dict | None:
    p = folder / name / "row.json"
    return json.loads(p.read_text()) if p.is_file() else None


def _f(v, fmt: str) -> str:
    return "—" if v is None else fmt.format(v)


def table(runs: list[tuple[str, Path]], objects: list[str]) -> str:
    head = ["object"]
    for label, _ in runs:
        head += [f"{label}: Chamfer % all / obs", f"{label}: normal °", f"{label}: cov."]
    for label, _ in runs[1:]:
        head += [f"{label}/{runs[0][0]}: obs, normal"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    logs: list[list[tuple[float, float]]] = [[] for _ in runs[1:]]
    for name in objects:
        rows = [_row(folder, name) for _, folder in runs]
        if all(r is None for r in rows):
            continue
        cells = [name]
        for r in rows:
            if r is None:
                cells += ["—", "—", "—"]
                continue
            cells += [
                f"{r['chamfer_pct']:.3f} / {r['chamfer_obs_pct']:.3f}",
                f"{r['normal_deg']:.2f}",
                f"{r['coverage']:.3f}",
            ]
        first = rows[0]
        for k, r in enumerate(rows[1:]):
            if first is None or r is None:
                cells.append("—")
                continue
            obs = r["chamfer_obs_pct"] / first["chamfer_obs_pct"]
            nrm = r["normal_deg"] / first["normal_deg"]
            logs[k].append((math.log(obs), math.log(nrm)))
            cells.append(f"{obs:.2f}, {nrm:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    if len(runs) > 1:
        cells = ["geometric mean of the ratios"] + ["", "", ""] * len(runs)
        for pairs in logs:
            if not pairs:
                cells.append("—")
                continue
            g = [math.exp(sum(p[i] for p in pairs) / len(pairs)) for i in (0, 1)]
            cells.append(f"{g[0]:.3f}, {g[1]:.3f} ({len(pairs)} objects)")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", metavar="LABEL=FOLDER", help="suite output folders")
    ap.add_argument("--objects", nargs="+", default=None, help="objects (default: all)")
    args = ap.parse_args(argv)
    runs = []
    for item in args.runs:
        label, sep, folder = item.partition("=")
        if not sep or not Path(folder).is_dir():
            ap.error(f"expected LABEL=FOLDER with an existing folder, got {item!r}")
        runs.append((label, Path(folder)))
    print(table(runs, args.objects or list(all_objects())), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
