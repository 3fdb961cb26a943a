#!/bin/sh
# Valgrind memcheck of a short train + render + eval (ngp and vanilla fields) on a small
# generated Blender-format scene. Any memcheck error, or a definite leak, fails the run.
# Usage: sh scripts/memcheck.sh     (about 5 minutes on 2 cores; logs in build-valgrind/)
set -e
cd "$(dirname "$0")/.."
sh scripts/install-deps.sh valgrind
cmake -B build-valgrind -DCMAKE_BUILD_TYPE=RelWithDebInfo -DBUILD_TESTING=OFF \
    -DCMAKE_C_FLAGS_RELWITHDEBINFO="-O2 -g" >/dev/null
cmake --build build-valgrind -j2 --target nerfc >/dev/null
B=build-valgrind
rm -rf $B/mc && mkdir -p $B/mc
python3 - $B/mc/data <<'PY'
import json, math, os, struct, sys, zlib
d = sys.argv[1]
def png(path, w, h, px):
    raw = b"".join(b"\0" + bytes(v for x in range(w) for v in px(x, y)) for y in range(h))
    ck = lambda t, b: struct.pack(">I", len(b)) + t + b + struct.pack(">I", zlib.crc32(t + b))
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + ck(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0))
                + ck(b"IDAT", zlib.compress(raw)) + ck(b"IEND", b""))
for split, n in (("train", 6), ("test", 2)):
    os.makedirs(os.path.join(d, split), exist_ok=True)
    frames = []
    for i in range(n):
        a = 2 * math.pi * (i + 0.5 * (split == "test")) / n
        cx, cz = 4 * math.sin(a), 4 * math.cos(a)
        m = [[math.cos(a), 0, math.sin(a), cx], [0, 1, 0, 0], [-math.sin(a), 0, math.cos(a), cz],
             [0, 0, 0, 1]]
        inside = lambda x, y: (x - 15.5) ** 2 + (y - 15.5) ** 2 < 100
        png(os.path.join(d, split, "r_%d.png" % i), 32, 32,
            lambda x, y: (200, 60 + 5 * i, 90, 255) if inside(x, y) else (0, 0, 0, 0))
        frames.append({"file_path": "./%s/r_%d" % (split, i), "transform_matrix": m})
    with open(os.path.join(d, "transforms_%s.json" % split), "w") as f:
        json.dump({"camera_angle_x": 0.69, "frames": frames}, f)
PY
VG="valgrind --error-exitcode=99 --leak-check=full --errors-for-leak-kinds=definite --show-leak-kinds=definite --track-origins=yes"
export OMP_NUM_THREADS=2 OPENBLAS_NUM_THREADS=1
run() {
    name=$1; shift
    if $VG --log-file=$B/mc/$name.log ./$B/nerfc "$@" >/dev/null 2>&1; then
        echo "$name: clean ($(grep -o 'ERROR SUMMARY: [0-9]* errors' $B/mc/$name.log))"
    else
        echo "$name: FAILED, see $B/mc/$name.log"; grep -A20 "ERROR SUMMARY\|Invalid\|uninitialised\|definitely" $B/mc/$name.log | head -40
        exit 1
    fi
}
run train_ngp train --data $B/mc/data --out $B/mc/ngp --force --steps 30 --levels 4 --log2-table 12 \
    --grid-res 16 --batch-samples 4096 --quiet
run render_ngp render --model $B/mc/ngp/model.nrf --orbit 2 --width 24 --height 24 --out $B/mc/ngp_r
run eval_ngp eval --model $B/mc/ngp/model.nrf --data $B/mc/data --json
run resume_ngp train --resume $B/mc/ngp --steps 40 --quiet
run train_vanilla train --data $B/mc/data --out $B/mc/van --force --field vanilla --steps 5 --mlp-width 32 \
    --mlp-depth 2 --samples 8,8 --rays 64 --quiet
run render_vanilla render --model $B/mc/van/model.nrf --orbit 1 --width 16 --height 16 --depth --out $B/mc/van_r
echo "memcheck: all clean"
