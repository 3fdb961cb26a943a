#!/bin/sh
# Installs the Debian packages nerfc needs to build and test. Safe to run twice.
# Usage: sh scripts/install-deps.sh [fuzz] [valgrind] [bench]
set -e
PKGS="build-essential cmake pkg-config libcjson-dev libpng-dev libjpeg62-turbo-dev zlib1g-dev \
libcivetweb-dev libcmocka-dev python3-numpy chromium chromium-driver python3-selenium ffmpeg \
libopenmpi-dev openmpi-bin libmeshoptimizer-dev"
# libcivetweb-dev is the viewer's HTTP + WebSocket server; ffmpeg is for the video tests (render
# --video, JPEG inputs); chromium for the HTML report test, and with chromium-driver and
# python3-selenium for the browser tests of the viewer and the baked page (tests/test_viewer.py,
# tests/test_baked_browser.py: WebGL2 through SwiftShader); OpenMPI for training,
# rendering and evaluation over several processes (mpirun; tests/test_mpi.py); libmeshoptimizer-dev
# is export mesh's simplifier. The mesh tests' tools (tests/mesh_tools: the Khronos glTF validator
# and three.js, pinned in its package-lock.json) come from npm, with Debian's nodejs and npm where
# no node is installed.
# Optional groups: `fuzz` (clang and libFuzzer, for fuzz/run.sh), `valgrind` (scripts/memcheck.sh),
# `bench` (OpenBLAS, which bench/bench_gemm compares the project's SGEMM against; nerfc never links it).
for g in "$@"; do
    case "$g" in
    fuzz) PKGS="$PKGS clang libclang-rt-dev libomp-dev" ;;
    valgrind) PKGS="$PKGS valgrind" ;;
    bench) PKGS="$PKGS libopenblas-dev" ;;
    *) echo "install-deps.sh: unknown group '$g' (fuzz, valgrind, bench)" >&2; exit 2 ;;
    esac
done
command -v node >/dev/null 2>&1 && command -v npm >/dev/null 2>&1 || PKGS="$PKGS nodejs npm"
missing=""
for p in $PKGS; do
    dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"
done
if [ -n "$missing" ]; then
    SUDO=""
    [ "$(id -u)" -ne 0 ] && SUDO=sudo
    export DEBIAN_FRONTEND=noninteractive
    $SUDO apt-get update -qq
    $SUDO apt-get install -y -qq --no-install-recommends $missing
fi
# the mesh tests' npm tools, exactly as locked (again only when the lock changed)
TOOLS="$(cd "$(dirname "$0")/.." && pwd)/tests/mesh_tools"
if ! cmp -s "$TOOLS/package-lock.json" "$TOOLS/node_modules/.nerfc-lock" 2>/dev/null; then
    npm ci --prefix "$TOOLS" --no-audit --no-fund --loglevel=error
    cp "$TOOLS/package-lock.json" "$TOOLS/node_modules/.nerfc-lock"
fi
