#!/bin/sh
# Data-parallel training over MPI ranks (README "Several processes and machines"): the per-step
# compute time and the bytes each rank exchanges, measured here with 2 ranks, and the projected
# speed-up for N = 2..64 ranks on 10, 25 and 100 Gb/s links. Run it on a quiet machine:
#   sh bench/mpi.sh [DATA_DIR] [STEPS] > mpi.jsonl      (default lego_400, 300 steps)
# Prints JSON lines (measurements, then one line per projected case) and the projection as a
# Markdown table on stderr.
#
# Model (strong scaling: the global batch stays the same; every rank computes its share, sums
# one segment of the gradient and runs Adam on it, then the segments are shared):
#   T(N) = C / N + F + X(N),   X(N) = 2 (N - 1) / N * M / L + 2 (N - 1) a
#   speed-up(N) = (C + F) / T(N)
# C: the splittable compute of the whole batch on one rank (measured: 2 x (the 2-rank step time
# minus the waiting in collectives minus F)); F: the work every rank repeats (the occupancy-grid
# update, measured per step); M: the gradient's bytes (dense fp32); L: the link's bandwidth;
# a: the latency per message (10 us). No overlap of communication with compute is assumed.
set -e
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
B="$ROOT/build"
DATA=${1:-$ROOT/../shared/data/lego_400}
STEPS=${2:-300}
MPIRUN="mpirun --allow-run-as-root --oversubscribe"
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
"$B/nerfc" train --data "$DATA" --steps "$STEPS" --threads 2 --out "$TMP/one" > "$TMP/one.log" 2>&1
$MPIRUN -np 2 "$B/nerfc" train --data "$DATA" --steps "$STEPS" --threads 1 --out "$TMP/two" \
    > "$TMP/two.log" 2>&1
$MPIRUN -np 2 "$B/bench_dist" --reps 20 > "$TMP/dist.jsonl"
COMMIT=$(git -C "$ROOT" rev-parse --short HEAD 2>/dev/null || echo unknown)
python3 - "$TMP" "$STEPS" "$COMMIT" <<'EOF'
import json, re, sys, time
tmp, steps, commit = sys.argv[1], int(sys.argv[2]), sys.argv[3]
def trained(log):
    t = open(log).read()
    m = re.search(r"trained (\d+) steps in ([\d.]+)s \((\d+) rays/s, ([\d.]+)s in occupancy", t)
    w = re.search(r"ranks: ([\d.]+) MB sent per step by rank 0, ([\d.]+) ms per step waiting", t)
    return (int(m.group(1)), float(m.group(2)), float(m.group(3)), float(m.group(4)),
            (float(w.group(1)), float(w.group(2)) / 1e3) if w else None)
s1, t1, r1, g1, _ = trained(tmp + "/one.log")
s2, t2, r2, g2, (mb, wait) = trained(tmp + "/two.log")
dist = [json.loads(l) for l in open(tmp + "/dist.jsonl") if l.startswith("{")]
step1, step2, F = t1 / s1, t2 / s2, g2 / s2
C = 2 * (step2 - wait - F)
M = 4 * 12196496 / 1e6 if not dist else dist[0]["params"] * 4 / 1e6  # MB, dense fp32
base = dict(commit=commit, date=time.strftime("%Y-%m-%d"), steps=steps)
print(json.dumps(dict(base, bench="mpi_measured", one_process_2_threads_step_s=round(step1, 4),
                      one_process_rays_per_s=r1, two_ranks_step_s=round(step2, 4),
                      two_ranks_rays_per_s=r2, ratio=round(r2 / r1, 3),
                      wait_s_per_step=round(wait, 4), mb_sent_per_step=mb,
                      grid_s_per_step=round(F, 4), compute_C_s=round(C, 4), gradient_mb=M)))
for d in dist:
    print(json.dumps(dict(base, **d)))
rows = []
for gbps in (10, 25, 100):
    L = gbps / 8 * 1e3  # MB/s
    for N in (2, 4, 8, 16, 32, 64):
        X = 2 * (N - 1) / N * M / L + 2 * (N - 1) * 10e-6
        T = C / N + F + X
        sp = (C + F) / T
        rows.append((gbps, N, T, X, sp))
        print(json.dumps(dict(base, bench="mpi_projection", gbps=gbps, ranks=N,
                              step_s=round(T, 4), comm_s=round(X, 4), speedup=round(sp, 2),
                              efficiency=round(sp / N, 3))))
out = ["| link | " + " | ".join("N=%d" % n for n in (2, 4, 8, 16, 32, 64)) + " |",
       "|---|" + "---|" * 6]
for gbps in (10, 25, 100):
    out.append("| %d Gb/s | " % gbps + " | ".join(
        "%.1fx (%.0f ms)" % (r[4], 1e3 * r[2]) for r in rows if r[0] == gbps) + " |")
sys.stderr.write("\n".join(out) + "\n")
EOF
