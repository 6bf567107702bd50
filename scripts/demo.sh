#!/usr/bin/env bash
# The main job: simulate a 300 mm wafer on the default rig, decode its
# fringes, and write the decoded screen-coordinate maps and their pictures.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/build.sh >/dev/null
LAB=build/default/host_tools/pmd-lab/pmd-lab
OUT=${1:-out/demo}
mkdir -p "$OUT"
"$LAB" simulate firmware/sim/scenes/wafer300_bow_bump.json --out "$OUT/dataset"
"$LAB" decode "$OUT/dataset" --out "$OUT/decoded"
echo
echo "dataset:  $OUT/dataset (dataset.json + frames/)"
echo "decoded:  $OUT/decoded (u.tif v.tif sigma_u.tif sigma_v.tif modulation.tif, summary.json)"
echo "pictures: $OUT/decoded/u.png $OUT/decoded/v.png $OUT/decoded/modulation.png"
