#!/bin/sh
# The speed guard's benchmarks and their ratios (scripts/bench.py says how):
#   ./scripts/bench.sh --out bench-report.json --markdown docs/performance.md
exec /usr/bin/python3 "$(dirname "$0")/bench.py" "$@"
