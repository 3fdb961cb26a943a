#!/bin/sh
# End-to-end benchmarks of BENCHMARKS.md (lego 60/300/1800 s, fox, vanilla, demo, mesh, video):
# one JSON line per figure on stdout, with the commit, the command, the machine and the date.
#   sh bench/e2e.sh lego60 >> e2e.jsonl          # one case (sh bench/e2e.sh --help: all options)
# Run it on a quiet machine: the figures are wall-clock ones.
exec python3 "$(dirname "$0")/e2e.py" "$@"
