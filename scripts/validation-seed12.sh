#!/usr/bin/env bash
# Validation seed 12 (never used before round 16z; not an evaluation seed), 100 per split, for
# round 10 (built into the binary of 67dca1b), round 16z and round 17 (BENCHMARKS.md "The shipped
# checkpoint"). The rule, written before it ran: the better of 16z and 17 ships when it beats
# round 10 by at least 16 of 800.
#   scripts/validation-seed12.sh ASTRA OUT     # e.g. work/bin/astra-67dca1b /tmp/val12
set -euo pipefail
A=${1:?the astra binary (of 67dca1b: round 10 built in)}
OUT=${2:?the output folder}
mkdir -p "$OUT"
one() { # NAME ARGS...
  local name=$1
  shift
  if [ ! -f "$OUT/$name.json" ]; then
    "$A" eval scenarios/suites/eval.toml "$@" --episodes 100 --seed 12 --json > "$OUT/$name.json.tmp"
    mv "$OUT/$name.json.tmp" "$OUT/$name.json"
  fi
}
one r10
one r16z --checkpoint work/astra-round16/export-r16z
one r17 --checkpoint work/astra-round17/export-r17
