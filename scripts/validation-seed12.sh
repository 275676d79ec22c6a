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
# Rounds 18 and 19 (policy/recipes/astra-small-round18.sh, -round19.sh; binary of ee5face or
# later): each ships when it beats round 16z's 740 by at least 16 (round 18 737: not shipped;
# round 19 756: shipped).
if [ -f work/astra-round18/export-r18/model.safetensors ]; then
  one r18 --checkpoint work/astra-round18/export-r18
fi
if [ -f work/astra-round19/export-r19/model.safetensors ]; then
  one r19 --checkpoint work/astra-round19/export-r19
fi
