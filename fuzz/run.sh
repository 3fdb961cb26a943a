#!/bin/sh
# Builds the libFuzzer targets (clang, ASan+UBSan) in build-fuzz and runs each one for SECONDS
# (default 600), two at a time, on a working corpus seeded from fuzz/corpus/<target>.
# Usage: sh fuzz/run.sh [SECONDS] [TARGET...]   Logs: build-fuzz/logs/<target>.log
# Any crash, leak, hang (> 10 s per input), sanitizer report or allocation over 2 GiB stops
# that target and leaves the input in build-fuzz/artifacts/.
set -e
cd "$(dirname "$0")/.."
sh scripts/install-deps.sh fuzz
secs=${1:-600}
[ $# -gt 0 ] && shift
targets=${*:-"image npy nrf transforms blender camera_path colmap_text colmap_bin"}
CC=clang cmake -B build-fuzz -DCMAKE_BUILD_TYPE=Release -DNRF_FUZZ=ON -DBUILD_TESTING=OFF \
    -DCMAKE_C_FLAGS="-fsanitize=address,undefined,fuzzer-no-link -fno-sanitize-recover=all -fno-omit-frame-pointer -g -DFUZZING_BUILD_MODE_UNSAFE_FOR_PRODUCTION" \
    -DCMAKE_C_FLAGS_RELEASE="-O1 -DNDEBUG" >/dev/null
cmake --build build-fuzz -j2 >/dev/null
mkdir -p build-fuzz/logs build-fuzz/artifacts
run_one() {
    t=$1
    mkdir -p build-fuzz/corpus/$t
    dict=""
    [ -f fuzz/$t.dict ] && dict="-dict=fuzz/$t.dict"
    [ $t = blender ] && dict="-dict=fuzz/transforms.dict" # the same JSON keys
    OMP_NUM_THREADS=1 ASAN_OPTIONS=detect_leaks=1 ./build-fuzz/fuzz_$t -max_total_time=$secs \
        -timeout=10 -rss_limit_mb=2048 -malloc_limit_mb=2048 -print_final_stats=1 \
        -artifact_prefix=build-fuzz/artifacts/$t- $dict build-fuzz/corpus/$t fuzz/corpus/$t \
        >build-fuzz/logs/$t.log 2>&1 && rc=0 || rc=$?
    execs=$(grep -o 'stat::number_of_executed_units: [0-9]*' build-fuzz/logs/$t.log | grep -o '[0-9]*$')
    cov=$(grep -o 'cov: [0-9]*' build-fuzz/logs/$t.log | tail -1 | grep -o '[0-9]*$')
    n=$(ls build-fuzz/corpus/$t | wc -l)
    found=$(ls build-fuzz/artifacts | grep -c "^$t-" || true)
    echo "$t: exit $rc, ${secs} s, ${execs:-?} inputs, ${cov:-?} edges covered, corpus $n files, $found findings"
    return $rc
}
set -- $targets
status=0
while [ $# -gt 0 ]; do
    a=$1; shift
    if [ $# -gt 0 ]; then
        b=$1; shift
        run_one $a & pa=$!
        run_one $b || status=1
        wait $pa || status=1
    else
        run_one $a || status=1
    fi
done
exit $status
