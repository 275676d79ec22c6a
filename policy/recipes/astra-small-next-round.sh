#!/usr/bin/env bash
# One more round of policy/checkpoints/astra-small/: the checkpoint of a commit acts (DAgger, its
# f16 weights as shipped) beside fresh DART data, and is continued on the new data only; the
# new round is kept by a rule fixed before any of its numbers. Rounds 10 and 11 are this
# script with their parameters (astra-small-round10.sh, astra-small-round11.sh); run those.
#
# Parameters (environment):
#   FROM       the commit whose policy/checkpoints/astra-small acts and is continued (required)
#   NAME       the new round (r10, r11, ...; required): WORK/NAME is its training run
#   WORK       the folder of everything (default work/astra-NAME)
#   DART DART_SEED             DART episodes: the expert acts with 1 cm grasp noise (1200)
#   DAGGER DAGGER_SEED         DAgger episodes with FROM's checkpoint acting (800)
#   MISSES MISS_SEED           more DAgger episodes whose first grasp is forced beside the
#                              object (400)
#   BETA       the share of decisions where the expert's label is executed (0.2)
#   EPOCHS     epochs of the continuation (4)
#   CONFIG     the training configuration (policy/configs/astra-small-binned-fresh-all.toml)
#   VAL_MIN SEL_MIN            the rule: kept when validation (the evaluation suite at seed
#                              11, 40 per split, 320 in all; never the evaluation seeds) >=
#                              VAL_MIN and selection (the training suite at seed 1000, 40) >=
#                              SEL_MIN (required)
#   OUT        where a kept round is exported (default WORK/astra-small)
#   RECIPE     the card's recipe line of a kept round (default: this script and its parameters)
#   ASTRA      a binary built beforehand (default: cargo build --release)
# All data come from the stretched training suite (scenarios/suites/train.toml). Every stage
# is resumable and deterministic by its seed: rerun after an interruption and it continues
# (finished stages are skipped, training resumes).
set -euo pipefail
cd "$(dirname "$0")/../.."

: "${FROM:?FROM: the commit whose checkpoint acts}" "${NAME:?NAME: the new round}"
: "${VAL_MIN:?VAL_MIN: the rule}" "${SEL_MIN:?SEL_MIN: the rule}"
: "${DART_SEED:?}" "${DAGGER_SEED:?}" "${MISS_SEED:?}"
WORK=${WORK:-work/astra-$NAME}
OUT=${OUT:-$WORK/astra-small}
DART=${DART:-1200}
DAGGER=${DAGGER:-800}
MISSES=${MISSES:-400}
BETA=${BETA:-0.2}
EPOCHS=${EPOCHS:-4}
CONFIG=${CONFIG:-policy/configs/astra-small-binned-fresh-all.toml}
SUITE=scenarios/suites/train.toml
RECIPE=${RECIPE:-"FROM=$FROM NAME=$NAME DART=$DART/$DART_SEED DAGGER=$DAGGER/$DAGGER_SEED MISSES=$MISSES/$MISS_SEED BETA=$BETA EPOCHS=$EPOCHS CONFIG=$CONFIG bash policy/recipes/astra-small-next-round.sh"}
mkdir -p "$WORK"
if [ -z "${ASTRA:-}" ]; then
  cargo build --release
  ASTRA=./target/release/astra
fi
stage() { echo "== $(date -u +%H:%M:%S) $*" >&2; }

PREV=$WORK/from
if [ ! -f "$PREV/model.safetensors" ]; then
  stage "1. the weights of $FROM:policy/checkpoints/astra-small into $PREV"
  mkdir -p "$PREV"
  for f in model.safetensors config.json vocab.txt; do
    git show "$FROM:policy/checkpoints/astra-small/$f" > "$PREV/$f.tmp"
    mv "$PREV/$f.tmp" "$PREV/$f"
  done
fi

stage "2. DART ($DART, seed $DART_SEED) beside DAgger with $FROM acting ($DAGGER, seed $DAGGER_SEED; $MISSES forced misses, seed $MISS_SEED)"
"$ASTRA" generate --suite "$SUITE" --episodes "$DART" --out "$WORK/dart" --seed "$DART_SEED" \
  --label expert --grasp-noise 0.01 --resume > "$WORK/dart.log" 2>&1 &
dart=$!
# The DART generation must not outlive a failure of the DAgger ones.
trap 'kill "$dart" 2> /dev/null || true' EXIT
"$ASTRA" generate --suite "$SUITE" --episodes "$DAGGER" --out "$WORK/dagger" \
  --seed "$DAGGER_SEED" --policy astra --checkpoint "$PREV" --label expert --beta "$BETA" \
  --grasp-noise 0 --resume
"$ASTRA" generate --suite "$SUITE" --episodes "$MISSES" --out "$WORK/dagger-miss" \
  --seed "$MISS_SEED" --policy astra --checkpoint "$PREV" --label expert --beta "$BETA" \
  --grasp-noise 0 --miss-first 1 --resume
wait "$dart" || { echo "the DART generation failed: $WORK/dart.log" >&2; exit 1; }
trap - EXIT

stage "3. $FROM's checkpoint continued $EPOCHS epochs with $CONFIG on the new data"
if [ ! -f "$WORK/$NAME.json" ]; then
  if [ -f "$WORK/$NAME/last/state.json" ]; then start=(--resume); else start=(--init "$PREV"); fi
  "$ASTRA" train --config "$CONFIG" --data "$WORK/dart" --data "$WORK/dagger" \
    --data "$WORK/dagger-miss" "${start[@]}" --out "$WORK/$NAME" --epochs "$EPOCHS" \
    --json > "$WORK/$NAME.json.tmp"
  mv "$WORK/$NAME.json.tmp" "$WORK/$NAME.json"
fi
EXPORT=$WORK/export-$NAME
[ -f "$EXPORT/model.safetensors" ] ||
  "$ASTRA" policy export --checkpoint "$WORK/$NAME/best" --out "$EXPORT" --f16

stage "4. validation (eval suite, seed 11) and selection (train suite, seed 1000) of $EXPORT"
eval_once() { # FILE ARGS...: astra eval ARGS --json into WORK/FILE-KEY.json (KEY: the round's
  # weights, so a retrained round is evaluated again); prints the file. Inside $(...) errexit
  # does not hold: every step checks itself, and a failed evaluation leaves no file behind.
  local key f
  key=$(sha256sum < "$EXPORT/model.safetensors" | cut -c1-12) || return 1
  f="$WORK/$1-$key.json"; shift
  if [ ! -f "$f" ]; then
    "$ASTRA" eval "$@" --json > "$f.tmp" && mv "$f.tmp" "$f" || { rm -f "$f.tmp"; return 1; }
  fi
  echo "$f"
}
val=$(eval_once "val11-$NAME" scenarios/suites/eval.toml --checkpoint "$EXPORT" \
  --episodes 40 --seed 11)
sel=$(eval_once "select-$NAME" "$SUITE" --checkpoint "$EXPORT" --episodes 40 --seed 1000)
successes() { python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['overall']['successes'])" "$1"; }
v=$(successes "$val")
s=$(successes "$sel")
stage "$NAME: validation $v/320 (rule >= $VAL_MIN), selection $s/40 (rule >= $SEL_MIN)"
if [ "$v" -ge "$VAL_MIN" ] && [ "$s" -ge "$SEL_MIN" ]; then
  "$ASTRA" policy export --checkpoint "$WORK/$NAME/best" --out "$OUT" --f16 --name astra-small \
    --recipe "$RECIPE"
  stage "kept: $OUT"
else
  stage "not kept: $FROM's checkpoint stays"
fi
