#!/usr/bin/env bash
# Round 10 of policy/checkpoints/astra-small/, the shipped checkpoint, from the weights of the
# round it continues: round 7 (shipped in 870e684, the built-in checkpoint until round 10).
# This is how the shipped round 10 was made (work/astra-v12 on the machine that ran it, binary
# of 950cb3c): the data of rounds 0-7 went with an earlier machine, so the last round is the
# one that can be rerun from the repository alone. About 1 h 15 min here (2 cores): 28 min of
# data (DART beside DAgger), 36 min of training (4 epochs of 135 steps), 3 min of validation
# and selection. Every stage is resumable and deterministic by its seed: rerun the script
# after an interruption and it continues (finished stages are skipped, training resumes).
#
#   bash policy/recipes/astra-small-round10.sh            # into work/astra-round10/
#
# Stages (policy/recipes/astra-small.sh stage 4g is the same round in the from-scratch recipe):
#  1. Round 7's weights from git (ROUND7=DIR takes another checkpoint folder).
#  2. DART: the expert acts with 1 cm grasp noise, expert labels (1200 episodes, seed 20),
#     beside DAgger with round 7 acting (its f16 weights, as shipped; the expert's label executed
#     in 20 % of the decisions; 800 episodes, seed 21) and 400 more whose first grasp is forced
#     beside the object (seed 22), all on the stretched training suite
#     (scenarios/suites/train.toml).
#  3. Round 7 continued for 4 epochs with policy/configs/astra-small-binned-fresh-all.toml
#     (fresh words; whole prompts of fresh words in a share 0.2 of the trajectories) on the new
#     data only (2400 trajectories).
#  4. Validation (the evaluation suite at seed 11, 40 per split; never the evaluation seeds)
#     and selection (the training suite at seed 1000, 40) of the f16 export. The rule, fixed
#     before any number of this round: kept when validation >= round 7's 267 + 8 = 275/320 and
#     selection >= 36/40 (the shipped round: 276/320 and 38/40); then exported to OUT
#     (default work/astra-round10/astra-small; the evaluation for the card: BENCHMARKS.md "The
#     shipped checkpoint").
# ASTRA=PATH runs a binary built beforehand instead of building one.
set -euo pipefail
cd "$(dirname "$0")/../.."

WORK=${WORK:-work/astra-round10}
OUT=${OUT:-$WORK/astra-small}
SUITE=scenarios/suites/train.toml
mkdir -p "$WORK"
if [ -z "${ASTRA:-}" ]; then
  cargo build --release
  ASTRA=./target/release/astra
fi
stage() { echo "== $(date -u +%H:%M:%S) $*" >&2; }

ROUND7=${ROUND7:-$WORK/round7}
if [ ! -f "$ROUND7/model.safetensors" ]; then
  stage "1. round 7's weights (870e684:policy/checkpoints/astra-small) into $ROUND7"
  mkdir -p "$ROUND7"
  for f in model.safetensors config.json vocab.txt; do
    git show "870e684:policy/checkpoints/astra-small/$f" > "$ROUND7/$f.tmp"
    mv "$ROUND7/$f.tmp" "$ROUND7/$f"
  done
fi

stage "2. DART (1200, seed 20) beside DAgger with round 7 acting (800, seed 21; 400 forced misses, seed 22)"
"$ASTRA" generate --suite "$SUITE" --episodes 1200 --out "$WORK/dart4" --seed 20 \
  --label expert --grasp-noise 0.01 --resume > "$WORK/dart4.log" 2>&1 &
dart=$!
# The DART generation must not outlive a failure of the DAgger ones.
trap 'kill "$dart" 2> /dev/null || true' EXIT
"$ASTRA" generate --suite "$SUITE" --episodes 800 --out "$WORK/dagger4" --seed 21 \
  --policy astra --checkpoint "$ROUND7" --label expert --beta 0.2 --grasp-noise 0 --resume
"$ASTRA" generate --suite "$SUITE" --episodes 400 --out "$WORK/dagger4-miss" --seed 22 \
  --policy astra --checkpoint "$ROUND7" --label expert --beta 0.2 --grasp-noise 0 \
  --miss-first 1 --resume
wait "$dart" || { echo "the DART generation failed: $WORK/dart4.log" >&2; exit 1; }
trap - EXIT

stage "3. round 7 continued 4 epochs with fresh_all on the new data"
if [ ! -f "$WORK/r10.json" ]; then
  if [ -f "$WORK/r10/last/state.json" ]; then start=(--resume); else start=(--init "$ROUND7"); fi
  "$ASTRA" train --config policy/configs/astra-small-binned-fresh-all.toml \
    --data "$WORK/dart4" --data "$WORK/dagger4" --data "$WORK/dagger4-miss" "${start[@]}" \
    --out "$WORK/r10" --epochs 4 --json > "$WORK/r10.json.tmp"
  mv "$WORK/r10.json.tmp" "$WORK/r10.json"
fi
[ -f "$WORK/export-r10/model.safetensors" ] ||
  "$ASTRA" policy export --checkpoint "$WORK/r10/best" --out "$WORK/export-r10" --f16

stage "4. validation (eval suite, seed 11) and selection (train suite, seed 1000)"
eval_once() { # NAME ARGS...: astra eval ARGS --json into WORK/NAME-KEY.json (KEY: the round's
  # weights, so a retrained round is evaluated again); prints the file
  local key f
  key=$(sha256sum < "$WORK/export-r10/model.safetensors" | cut -c1-12) || return 1
  f="$WORK/$1-$key.json"; shift
  if [ ! -f "$f" ]; then
    "$ASTRA" eval "$@" --json > "$f.tmp" && mv "$f.tmp" "$f" || { rm -f "$f.tmp"; return 1; }
  fi
  echo "$f"
}
val=$(eval_once val11-r10 scenarios/suites/eval.toml --checkpoint "$WORK/export-r10" \
  --episodes 40 --seed 11)
sel=$(eval_once select-r10 "$SUITE" --checkpoint "$WORK/export-r10" --episodes 40 --seed 1000)
successes() { python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['overall']['successes'])" "$1"; }
v=$(successes "$val")
s=$(successes "$sel")
stage "round 10: validation $v/320 (rule >= 275), selection $s/40 (rule >= 36)"
if [ "$v" -ge 275 ] && [ "$s" -ge 36 ]; then
  "$ASTRA" policy export --checkpoint "$WORK/r10/best" --out "$OUT" --f16 --name astra-small \
    --recipe "bash policy/recipes/astra-small-round10.sh (round 10 of $WORK)"
  stage "kept: $OUT"
else
  stage "not kept: round 7 stays"
fi
