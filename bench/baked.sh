#!/bin/sh
# The baked renderer's figures (docs/baked.md): a model trained with --bakeable for SECONDS
# (reused when RUN/model.nrf exists), baked, both scored on the test split, the asset's size,
# and the baked CPU frame time (median over the test views; bench/bench_baked.c: wall and CPU
# time of the render) at the data's size and at 2x. Run it on a quiet machine (timings), or
# compare versions by the CPU times. Prints one JSON line.
# usage: sh bench/baked.sh [BUILD] [RUN] [SECONDS] [DATA] [EXTRA TRAIN/EVAL OPTIONS...]
#   lego: sh bench/baked.sh build /tmp/baked-lego 300 ../shared/data/lego_400
#   fox:  sh bench/baked.sh build /tmp/baked-fox 120 ../shared/data/fox --downscale 2
set -e
B=${1:-build}; R=${2:-/tmp/nerfc-baked}; T=${3:-300}; D=${4:-../shared/data/lego_400}
shift 4 2>/dev/null || shift $#
[ -f "$R/model.nrf" ] || "$B/nerfc" train --data "$D" --time "$T" --bakeable --out "$R" --quiet "$@"
[ -f "$R/eval_neural.json" ] ||
  "$B/nerfc" eval --model "$R/model.nrf" --data "$D" --split test --json "$@" > "$R/eval_neural.json"
t0=$(date +%s)
"$B/nerfc" export baked --model "$R/model.nrf" --out "$R/baked" 2> "$R/bake.log"
t1=$(date +%s)
"$B/nerfc" eval --baked "$R/baked" --data "$D" --split test --json "$@" > "$R/eval_baked.json"
# frame times on the test views: at the data's size and 2x (a real capture: its size only)
if [ -f "$D/transforms_test.json" ]; then
  "$B/bench_baked" "$R/baked/baked.nrf" "$D" 1 2 > "$R/frame_times.json"
else
  "$B/bench_baked" "$R/baked/baked.nrf" "$D" 1 > "$R/frame_times.json"
fi
python3 - "$R" "$((t1 - t0))" <<'PY'
import json, os, sys
r = sys.argv[1]
ld = lambda n: json.load(open(os.path.join(r, n)))
n, b, f = ld("eval_neural.json"), ld("eval_baked.json"), ld("frame_times.json")
print(json.dumps({"neural_psnr": round(n["psnr"], 2), "baked_psnr": round(b["psnr"], 2),
                  "drop_db": round(n["psnr"] - b["psnr"], 2),
                  "asset_mb": round(os.path.getsize(os.path.join(r, "baked", "baked.nrf")) / 1e6, 1),
                  "bake_s": int(sys.argv[2]), "eval_baked_view_median_s": b["render_seconds_median"],
                  "frames": f}))
PY
