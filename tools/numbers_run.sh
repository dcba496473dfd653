#!/usr/bin/env bash
# Run the six commands whose JSON numbers a refactor must keep, into DIR (default /tmp/numbers-<rev>).
# Compare two such folders with `python tools/compare_numbers.py BEFORE AFTER`.
set -euo pipefail
out=${1:-/tmp/numbers-$(git rev-parse --short HEAD)}
mkdir -p "$out"
udesmc reproduce section5 --quick --out "$out/section5" >/dev/null
udesmc reproduce section6 --quick --out "$out/section6" >/dev/null
udesmc validate-model --out "$out/validate" >/dev/null
udesmc chatter --quick --out "$out/chatter" >/dev/null
udesmc compare --quick --out "$out/compare" >/dev/null
udesmc identify --demo --out "$out/identify" >/dev/null
echo "$out"
