#!/bin/sh
# Runs every benchmark and prints their JSON lines on stdout. Run it on a quiet machine:
#   sh bench/run.sh [DATA_DIR] > bench.jsonl
# Each line carries the figure and its fraction of what this machine can do (FMA peak or a
# random-access rate measured on the spot). DATA_DIR (Blender format) defaults to the built-in
# scene.
set -e
B="$(dirname "$0")/../build"
"$B/bench_gemm" --threads 1,2
"$B/bench_mlp" --threads 1,2 --path both
"$B/bench_hashgrid" --threads 1,2 --tables 15,17,19 --configs 16x2,8x4
"$B/bench_train" "$@"
