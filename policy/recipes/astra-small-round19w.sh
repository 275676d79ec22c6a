#!/usr/bin/env bash
# Round 19w (issue 13, unseen_all's wrong objects): the shipped round 19 continued EPOCHS (4)
# on round 19's own data (its DART, DAgger and forced misses, seeds 78-80, and round 18's tall
# data) with more practice on unseen words (policy/configs/astra-small-words.toml:
# fresh_all_probability 0.5, fresh_distractor_probability 0.6). The control, which tells the
# config's effect from that of four more epochs, is the same script with round 19's config:
#   bash policy/recipes/astra-small-round19w.sh                 # round 19w, work/astra-round19w
#   NAME=r19c CONFIG=policy/configs/astra-small-binned-fresh-all-copy-grasp-z.toml \
#     bash policy/recipes/astra-small-round19w.sh               # the control, r19c
# Needs work/astra-round19 and work/astra-round18 (policy/recipes/astra-small-round19.sh and
# -round18.sh regenerate them from their seeds). Evaluated on validation seeds only: 11 (40
# per split) and 13 (100 per split, never used before; round 19 evaluated there too, as the
# baseline), plus the selection seed (train suite, 1000, 40). The rule, written before any
# of its numbers: the round ships when at seed 13 it beats round 19 by at least 16 of 800 and
# its selection is at least 36/40. Resumable: finished stages are skipped, training resumes.
# ASTRA=PATH runs a binary built beforehand (default ./target/release/astra). The summary (and
# the rule's verdict) is printed and appended to WORK/recipe.log.
# Measured (BENCHMARKS.md "The shipped checkpoint"): round 19w 732/800 at seed 13 against
# round 19's 749 (unseen_all 70 against 79): not shipped. Round 19m (word mentions,
#   NAME=r19m CONFIG=policy/configs/astra-small-mentions.toml bash policy/recipes/astra-small-round19w.sh)
# 773/800 (unseen_all 96, wrong objects 9 against 30), selection 40/40: ships (the built-in
# astra-small since then). The control r19c (round 19's configuration): 745/800, round 19 again.
set -euo pipefail
cd "$(dirname "$0")/../.."
NAME=${NAME:-r19w}
CONFIG=${CONFIG:-policy/configs/astra-small-words.toml}
EPOCHS=${EPOCHS:-4}
WORK=${WORK:-work/astra-round19w}
R19=${R19:-work/astra-round19}
R18=${R18:-work/astra-round18}
ASTRA=${ASTRA:-./target/release/astra}
FROM=$R19/export-r19
for d in "$FROM" "$R19/dart" "$R19/dagger" "$R19/dagger-miss" "$R18/dart-tall" "$R18/dagger-tall"; do
  [ -e "$d" ] || { echo "$d: missing (run round 18 and 19 first; see this header)" >&2; exit 2; }
done
mkdir -p "$WORK"
stage() { echo "== $(date -u +%H:%M:%S) $*" | tee -a "$WORK/recipe.log" >&2; }
if [ ! -f "$WORK/$NAME.json" ]; then
  stage "1. round 19 continued $EPOCHS epochs with $CONFIG on its own data"
  if [ -f "$WORK/$NAME/last/state.json" ]; then start=(--resume); else start=(--init "$FROM"); fi
  "$ASTRA" train --config "$CONFIG" --data "$R19/dart" --data "$R19/dagger" \
    --data "$R19/dagger-miss" --data "$R18/dart-tall" --data "$R18/dagger-tall" "${start[@]}" \
    --out "$WORK/$NAME" --epochs "$EPOCHS" --json > "$WORK/$NAME.json.tmp"
  mv "$WORK/$NAME.json.tmp" "$WORK/$NAME.json"
fi
EXPORT=$WORK/export-$NAME
[ -f "$EXPORT/model.safetensors" ] ||
  "$ASTRA" policy export --checkpoint "$WORK/$NAME/best" --out "$EXPORT" --f16
once() { # FILE ARGS...: astra eval ARGS --json into WORK/FILE.json unless it is there
  local f=$WORK/$1.json
  shift
  [ -f "$f" ] || { "$ASTRA" eval "$@" --json > "$f.tmp" && mv "$f.tmp" "$f"; }
}
stage "2. validation of $EXPORT: seed 11 (40 per split), seed 13 (100 per split), selection"
once "val11-$NAME" scenarios/suites/eval.toml --checkpoint "$EXPORT" --episodes 40 --seed 11
once "select-$NAME" scenarios/suites/train.toml --split train --checkpoint "$EXPORT" \
  --episodes 40 --seed 1000
once "val13-$NAME" scenarios/suites/eval.toml --checkpoint "$EXPORT" --episodes 100 --seed 13
once val13-r19 scenarios/suites/eval.toml --checkpoint "$FROM" --episodes 100 --seed 13
python3 - "$WORK" "$NAME" <<'PY' | tee -a "$WORK/recipe.log"
import json, sys
w, n = sys.argv[1:]
def load(f):
    return json.load(open(f"{w}/{f}.json"))
def line(r):
    return " ".join(f"{k} {s['successes']}" for k, s in r["splits"].items())
v11, sel, v13, b13 = (load(f) for f in (f"val11-{n}", f"select-{n}", f"val13-{n}", "val13-r19"))
a, b, s = v13["overall"]["successes"], b13["overall"]["successes"], sel["overall"]["successes"]
print(f"{n}: seed 11 {v11['overall']['successes']}/320 ({line(v11)}); selection {s}/40")
print(f"{n}: seed 13 {a}/800 ({line(v13)})")
print(f"r19: seed 13 {b}/800 ({line(b13)})")
print(f"rule (seed 13 >= {b + 16}, selection >= 36): {'ships' if a >= b + 16 and s >= 36 else 'not shipped'}")
PY
