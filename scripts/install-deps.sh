#!/bin/sh
# Installs the Debian packages nerfc needs to build and test. Safe to run twice.
# Usage: sh scripts/install-deps.sh [fuzz] [valgrind]
set -e
PKGS="build-essential cmake pkg-config libcjson-dev libpng-dev libjpeg62-turbo-dev zlib1g-dev \
libopenblas-dev libcmocka-dev python3-numpy chromium"
# Optional groups: `fuzz` (clang and libFuzzer, for fuzz/run.sh), `valgrind` (scripts/memcheck.sh).
for g in "$@"; do
    case "$g" in
    fuzz) PKGS="$PKGS clang libclang-rt-dev libomp-dev" ;;
    valgrind) PKGS="$PKGS valgrind" ;;
    *) echo "install-deps.sh: unknown group '$g' (fuzz, valgrind)" >&2; exit 2 ;;
    esac
done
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
