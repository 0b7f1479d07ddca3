#!/usr/bin/env bash
# One prepared script for a lent CUDA machine (issue 7): the `fast` and `paper`
# presets on the same simulated spot scene, accuracy against wall time, and the
# card's name. Budget-aware: MINUTES per preset (default 4), so the whole run
# fits a 15-minute device lease with set-up. Usage, from the repository root:
#   bash benchmarks/gpu_fast_vs_paper.sh [OUT] [MINUTES]
# Writes OUT/{fast,paper}/curve.json and OUT/summary.md (paste into BENCHMARKS.md).
set -euo pipefail
OUT=${1:-gpu-bench}
MIN=${2:-4}
mkdir -p "$OUT"
python -c "import torch; assert torch.cuda.is_available(), 'no CUDA device'; print(torch.cuda.get_device_name(0))" | tee "$OUT/gpu.txt"
MESH=${TPMVS_SHARED:-../shared}/data/meshes/spot.obj
[ -f "$MESH" ] || MESH=vase   # no shared data on the machine: the built-in vase
[ -d "$OUT/scene" ] || tpmvs simulate "$MESH" "$OUT/scene" --quiet
EVAL="$(python -c "m=$MIN; print(' '.join(str(round(m*f,2)) for f in (0.25, 0.5, 1.0)))")"
for p in fast paper; do
  # snapshots at 256³ for both (the paper preset's 512³ would eat the lease)
  python benchmarks/bench_fast.py "$OUT/scene" --preset "$p" --clock wall --minutes "$MIN" \
    --eval-at $EVAL --set mesh_resolution=256 --out "$OUT/$p" --label "$p" | tee "$OUT/$p.md"
done
{ echo "GPU: $(cat "$OUT/gpu.txt"), date $(date -u +%F), scene $MESH, $MIN wall min per preset"; cat "$OUT/fast.md" "$OUT/paper.md"; } > "$OUT/summary.md"
cat "$OUT/summary.md"
