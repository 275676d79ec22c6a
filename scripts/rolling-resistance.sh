#!/usr/bin/env bash
# How much an evaluation owes to the simulator's rolling resistance (SimOptions::rolling_resistance,
# 1 mm by default since 1020667; rapier's point contacts have none): the evaluation suite at
# other values of it (`rolling_resistance` in a copy's [suite]), validation seed 11, never the
# evaluation seeds. For each value B (m) it writes OUT/recovery-B.json (seen_2_4 and
# unseen_color with the first grasp forced beside the object, 40 each) and, for the values in
# VALIDATION, OUT/validation-B.json (every split, 40 each); the summary prints the successes.
#
#   scripts/rolling-resistance.sh [ASTRA] [OUT]    (defaults: target/release/astra, /tmp/rolling)
#   VALUES="0 0.00025 0.0005 0.001" VALIDATION="0 0.001" EPISODES=40 SEED=11
#   POLICY=expert | CHECKPOINT=DIR                (default: the built-in checkpoint)
set -euo pipefail
cd "$(dirname "$0")/.."
astra=${1:-target/release/astra}
out=${2:-/tmp/rolling}
values=${VALUES:-0 0.00025 0.0005 0.001}
validation=${VALIDATION:-0 0.001}
episodes=${EPISODES:-40}
seed=${SEED:-11}
who=()
[ -n "${CHECKPOINT:-}" ] && who=(--checkpoint "$CHECKPOINT")
[ -n "${POLICY:-}" ] && who+=(--policy "$POLICY")
mkdir -p "$out"
cp scenarios/suites/train.toml "$out/train.toml"
all=$(printf '%s\n' $values $validation | sort -gu)
for b in $all; do
  [[ $b =~ ^[0-9]*\.?[0-9]+$ ]] || { echo "$b: not a length in metres" >&2; exit 2; }
  awk -v b="$b" '{ print } /^name = "eval"$/ { print "rolling_resistance = " b }' \
    scenarios/suites/eval.toml > "$out/eval-$b.toml"
  grep -q "^rolling_resistance = $b$" "$out/eval-$b.toml" ||
    { echo "$out/eval-$b.toml: could not set rolling_resistance" >&2; exit 1; }
done
run() { # FILE ARGS...
  local f=$1
  shift
  [ -f "$f" ] && return 0
  "$astra" eval "$@" "${who[@]}" --episodes "$episodes" --seed "$seed" --json > "$f.tmp"
  mv "$f.tmp" "$f"
}
for b in $values; do
  run "$out/recovery-$b.json" "$out/eval-$b.toml" --split seen_2_4 --split unseen_color --miss-first 1
done
for b in $validation; do
  run "$out/validation-$b.json" "$out/eval-$b.toml"
done
python3 - "$out" $all <<'EOF'
import json, os, sys
out = sys.argv[1]
for b in sys.argv[2:]:
    row = [f"{float(b) * 1000:5.2f} mm"]
    for kind in ["recovery", "validation"]:
        f = f"{out}/{kind}-{b}.json"
        if os.path.exists(f):
            r = json.load(open(f))
            o = r["overall"]
            by = " ".join(f"{k} {s['successes']}" for k, s in r["splits"].items())
            row.append(f"{kind} {o['successes']}/{o['episodes']} ({by})")
    print("  ".join(row))
EOF
