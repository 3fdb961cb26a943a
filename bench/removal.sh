#!/bin/sh
# The object-removal benchmark (BENCHMARKS.md "Object removal"): nerfc demo --removal on the
# built-in removal scene at 400x400 with 80 training views, 300 s per variant (Masked NeRF,
# inpaintings without confidence, the full method, and a run on the scene without the object),
# each scored inside the masks of the 20 test views. Prints the table and writes
# OUT/removal.json.
#   sh bench/removal.sh OUT [more nerfc demo options]
# The scene and the inpaintings (a preprocessing step, cached in OUT/inpaint and left out of
# the time budget) are made first at low priority (PREP_NICE, default 19; 0 where the whole
# script runs on a quiet machine that stops low-priority work); run the timed part on a quiet
# machine.
set -e
out=${1:-removal_bench}
[ $# -gt 0 ] && shift
here=$(cd "$(dirname "$0")/.." && pwd)
nerfc=${NERFC:-$here/build/nerfc}
args="--removal --out $out --side 400 --views 80 --test-views 20"
echo "removal bench: commit $(git -C "$here" rev-parse --short HEAD), $(nproc) cores, $(date -u +%FT%TZ)"
# the scene and the inpaintings, cached (one training step of the inpainted variant)
nice -n "${PREP_NICE:-19}" "$nerfc" demo $args --steps 1 --variants 2 "$@" > "$out.prep.log" 2>&1
"$nerfc" demo $args --time 300 "$@"
