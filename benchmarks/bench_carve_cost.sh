#!/bin/bash
# What the carve term, the pull and silhouette components cost `fast` in time: the same
# scene reconstructed by `fast` as it is and by `fast` with all three off (as before the
# sixth session), one after the other on an otherwise idle box, default threads, in the
# order old, new, old, new (so a drift in the box's speed shows). Prints wall seconds
# and the new/old ratio.
#
#   bash benchmarks/bench_carve_cost.sh SCENE [OUT]      # e.g. /tmp/s/cache/spot__v24_e20
set -euo pipefail
scene=${1:?usage: bench_carve_cost.sh SCENE [OUT]}
out=${2:-$(mktemp -d)}
mkdir -p "$out"
run() {  # label, extra args
  local t0 t1
  t0=$(date +%s.%N)
  tpmvs reconstruct "$scene" "$out/$1" --preset fast --no-progress "${@:2}" > "$out/$1.log" 2>&1 ||
    { echo "tpmvs reconstruct failed: $out/$1.log" >&2; exit 1; }
  t1=$(date +%s.%N)
  python -c "print(f'{$t1 - $t0:.1f}')"
}
old=(--set lambda_carve=0 --set lambda_points=0 --set silhouette_components=false)
o1=$(run old1 "${old[@]}")
n1=$(run new1)
o2=$(run old2 "${old[@]}")
n2=$(run new2)
python - "$o1" "$n1" "$o2" "$n2" <<'PY'
import sys
o1, n1, o2, n2 = map(float, sys.argv[1:])
print(f"old {o1:.0f} s, {o2:.0f} s; new {n1:.0f} s, {n2:.0f} s; new/old {(n1 + n2) / (o1 + o2):.2f}")
PY
