#!/usr/bin/env bash
# What the executor's `raise_grasps` (EpisodeParams::raise_grasps: a grasp goal at which the
# empty hand would reach the objects with more than its fingers is moved back up its approach
# axis) changes: the evaluation suite as it is and a copy with `raise_grasps = true` in its
# [suite], on validation seed 11 (never the evaluation seeds), the same episodes (episode seeds
# derive from the seed, the split and the index, not the suite). Writes OUT/plain.json and
# OUT/raised.json and prints the successes by split.
#
#   scripts/raise-grasps.sh [ASTRA] [OUT]        (defaults: target/release/astra, /tmp/raise-grasps)
#   EPISODES=40 SEED=11 SPLITS="unseen_shape unseen_all" (default: every split)
#   POLICY=expert | CHECKPOINT=DIR               (default: the built-in checkpoint)
set -euo pipefail
cd "$(dirname "$0")/.."
astra=${1:-target/release/astra}
out=${2:-/tmp/raise-grasps}
episodes=${EPISODES:-40}
seed=${SEED:-11}
who=()
[ -n "${CHECKPOINT:-}" ] && who=(--checkpoint "$CHECKPOINT")
[ -n "${POLICY:-}" ] && who+=(--policy "$POLICY")
splits=()
for s in ${SPLITS:-}; do splits+=(--split "$s"); done
mkdir -p "$out"
cp scenarios/suites/train.toml "$out/train.toml"
awk '{ print } /^name = "eval"$/ { print "raise_grasps = true" }' \
  scenarios/suites/eval.toml > "$out/eval-raised.toml"
grep -q "^raise_grasps = true$" "$out/eval-raised.toml" ||
  { echo "$out/eval-raised.toml: could not set raise_grasps" >&2; exit 1; }
run() { # FILE SUITE
  [ -f "$1" ] && return 0
  "$astra" eval "$2" "${splits[@]}" "${who[@]}" --episodes "$episodes" --seed "$seed" \
    --json > "$1.tmp"
  mv "$1.tmp" "$1"
}
run "$out/plain.json" scenarios/suites/eval.toml
run "$out/raised.json" "$out/eval-raised.toml"
python3 - "$out" <<'PY'
import json, sys
out = sys.argv[1]
for kind in ["plain", "raised"]:
    r = json.load(open(f"{out}/{kind}.json"))
    o = r["overall"]
    by = " ".join(f"{k} {s['successes']}" for k, s in r["splits"].items())
    print(f"{kind:7} {o['successes']}/{o['episodes']} ({by})  simulator: {r.get('simulator')}")
PY
