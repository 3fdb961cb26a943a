#!/bin/sh
# A/B of two builds on the kernel and training-step benchmarks, in turn (A B A B ...), so a
# drifting machine affects both alike. Prints each run's figure and the median ratio B/A.
#   git worktree add /tmp/base <commit> && cmake -S /tmp/base -B /tmp/base/build && \
#     cmake --build /tmp/base/build -j2
#   sh bench/ab.sh /tmp/base/build build [ROUNDS]
# Figures: ngp training steps/s and render s/view (bench_train, built-in scene), vanilla training
# rays/s, hash-grid forward+backward samples/s (16x2, 2^19) and the ngp layers' summed forward
# and backward milliseconds (bench_mlp, small-layer path). Run it on a quiet machine.
set -e
A=${1:?usage: ab.sh BUILD_A BUILD_B [ROUNDS]}
B=${2:?usage: ab.sh BUILD_A BUILD_B [ROUNDS]}
ROUNDS=${3:-4}
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
fig() { # build name -> appends "name value" lines
    "$1/bench_train" --only ngp --ngp-steps 40 2>/dev/null | python3 -c '
import json, sys
for l in sys.stdin:
    d = json.loads(l)
    if d["bench"] == "ngp_train_step": print("ngp_train_steps_per_s", d["steps_per_sec"])
    if d["bench"] == "ngp_render": print("ngp_render_s_per_view", d["seconds_per_view"])'
    "$1/bench_train" --only vanilla --vanilla-steps 2 2>/dev/null | python3 -c '
import json, sys
for l in sys.stdin:
    d = json.loads(l)
    if d["bench"] == "vanilla_train_step": print("vanilla_train_rays_per_s", d["rays_per_sec"])'
    "$1/bench_hashgrid" --threads 2 --tables 19 --configs 16x2 2>/dev/null | python3 -c '
import json, sys
for l in sys.stdin:
    d = json.loads(l)
    if d["kernel"] == "summary": print("hashgrid_fwd_bwd_samples_per_s", d["samples_per_sec"])'
    "$1/bench_mlp" --threads 2 --path both 2>/dev/null | python3 -c '
import json, sys
tot = 0.0
for l in sys.stdin:
    d = json.loads(l)
    if d.get("path") == "small" and "ms" in d: tot += d["ms"]
if tot > 0: print("mlp_small_path_ms_sum", tot)'
}
i=0
while [ $i -lt "$ROUNDS" ]; do
    fig "$A" >> "$TMP/a"
    fig "$B" >> "$TMP/b"
    i=$((i + 1))
done
python3 - "$TMP/a" "$TMP/b" "$A" "$B" <<'EOF'
import statistics, sys
def read(p):
    d = {}
    for l in open(p):
        k, v = l.split()
        d.setdefault(k, []).append(float(v))
    return d
a, b = read(sys.argv[1]), read(sys.argv[2])
print("A = %s\nB = %s" % (sys.argv[3], sys.argv[4]))
for k in a:
    if k not in b: continue
    ra = [y / x for x, y in zip(a[k], b[k]) if x > 0]
    print("%-34s A %s  B %s  B/A median %.3f" % (k, " ".join("%.4g" % x for x in a[k]),
          " ".join("%.4g" % x for x in b[k]), statistics.median(ra)))
EOF
