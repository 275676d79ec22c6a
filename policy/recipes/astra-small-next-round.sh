#!/usr/bin/env bash
# One more round of policy/checkpoints/astra-small/: the checkpoint of a commit acts (DAgger, its
# f16 weights as shipped) beside fresh DART data, and is continued on the new data only; the
# new round is kept by a rule fixed before any of its numbers. Rounds 10, 11 and 12 are this
# script with their parameters (astra-small-round10.sh, -round11.sh, -round12.sh); run those.
#
# Parameters (environment):
#   FROM       the commit whose policy/checkpoints/astra-small acts and is continued (required)
#   FROM_DIR   instead of FROM's weights, this checkpoint folder's (an earlier round's export,
#              e.g. work/astra-round16/export-r16z); FROM then only names it on the card
#   MORE_DATA  more dataset folders (space-separated) to train on beside the new data
#   NAME       the new round (r10, r11, ...; required): WORK/NAME is its training run
#   WORK       the folder of everything (default work/astra-NAME)
#   DART DART_SEED             DART episodes: the expert acts with 1 cm grasp noise (1200)
#   DAGGER DAGGER_SEED         DAgger episodes with FROM's checkpoint acting (800)
#   MISSES MISS_SEED           more DAgger episodes whose first grasp is forced beside the
#                              object (400)
#   TALL_DART TALL_DART_SEED       more DART episodes on scenarios/suites/train-tall.toml (the
#                              box-shaped objects stretched 2-3 times: tall ones common; 0)
#   TALL_DAGGER TALL_DAGGER_SEED   more DAgger episodes there (0)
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
# The data come from the stretched training suite (scenarios/suites/train.toml) and, with
# TALL_DART or TALL_DAGGER, from its tall variant (scenarios/suites/train-tall.toml). Every stage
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
TALL_DART=${TALL_DART:-0}
TALL_DAGGER=${TALL_DAGGER:-0}
TALL=scenarios/suites/train-tall.toml
BETA=${BETA:-0.2}
EPOCHS=${EPOCHS:-4}
CONFIG=${CONFIG:-policy/configs/astra-small-binned-fresh-all.toml}
SUITE=scenarios/suites/train.toml
# Every count a whole number, and the seed of every generation that runs given: wrong ones
# stop the round here, not half an hour into it.
for v in DART DAGGER MISSES TALL_DART TALL_DAGGER EPOCHS VAL_MIN SEL_MIN; do
  [[ ${!v} =~ ^[0-9]+$ ]] || { echo "$v=${!v}: not a whole number" >&2; exit 2; }
done
[ "$TALL_DART" -eq 0 ] || : "${TALL_DART_SEED:?TALL_DART_SEED: the seed of the tall DART data}"
[ "$TALL_DAGGER" -eq 0 ] || : "${TALL_DAGGER_SEED:?TALL_DAGGER_SEED: the seed of the tall DAgger data}"
RECIPE=${RECIPE:-"FROM=$FROM NAME=$NAME DART=$DART/$DART_SEED DAGGER=$DAGGER/$DAGGER_SEED MISSES=$MISSES/$MISS_SEED TALL_DART=$TALL_DART/${TALL_DART_SEED:-} TALL_DAGGER=$TALL_DAGGER/${TALL_DAGGER_SEED:-} BETA=$BETA EPOCHS=$EPOCHS CONFIG=$CONFIG bash policy/recipes/astra-small-next-round.sh"}
mkdir -p "$WORK"
if [ -z "${ASTRA:-}" ]; then
  cargo build --release
  ASTRA=./target/release/astra
fi
stage() { echo "== $(date -u +%H:%M:%S) $*" >&2; }

PREV=$WORK/from
if [ -n "${FROM_DIR:-}" ] && [ ! -f "$PREV/model.safetensors" ]; then
  stage "1. the weights of $FROM_DIR into $PREV"
  mkdir -p "$PREV"
  for f in model.safetensors config.json vocab.txt; do
    cp "$FROM_DIR/$f" "$PREV/$f.tmp"
    mv "$PREV/$f.tmp" "$PREV/$f"
  done
fi
if [ ! -f "$PREV/model.safetensors" ]; then
  stage "1. the weights of $FROM:policy/checkpoints/astra-small into $PREV"
  mkdir -p "$PREV"
  for f in model.safetensors config.json vocab.txt; do
    git show "$FROM:policy/checkpoints/astra-small/$f" > "$PREV/$f.tmp"
    mv "$PREV/$f.tmp" "$PREV/$f"
  done
fi

stage "2. DART ($DART, seed $DART_SEED) beside DAgger with $FROM acting ($DAGGER, seed $DAGGER_SEED; $MISSES forced misses, seed $MISS_SEED)"
dart_all() { # the DART data, one generation after the other
  "$ASTRA" generate --suite "$SUITE" --episodes "$DART" --out "$WORK/dart" --seed "$DART_SEED" \
    --label expert --grasp-noise 0.01 --resume
  if [ "$TALL_DART" -gt 0 ]; then
    "$ASTRA" generate --suite "$TALL" --episodes "$TALL_DART" --out "$WORK/dart-tall" \
      --seed "${TALL_DART_SEED:?TALL_DART_SEED}" --label expert --grasp-noise 0.01 --resume
  fi
}
# In its own process group (job control), so that the whole job, the subshell and the
# generation it runs, can be stopped at once: the DART data must not outlive a failure of the
# DAgger generations.
set -m
dart_all > "$WORK/dart.log" 2>&1 &
dart=$!
set +m
trap 'kill -- -"$dart" 2> /dev/null || true' EXIT
"$ASTRA" generate --suite "$SUITE" --episodes "$DAGGER" --out "$WORK/dagger" \
  --seed "$DAGGER_SEED" --policy astra --checkpoint "$PREV" --label expert --beta "$BETA" \
  --grasp-noise 0 --resume
"$ASTRA" generate --suite "$SUITE" --episodes "$MISSES" --out "$WORK/dagger-miss" \
  --seed "$MISS_SEED" --policy astra --checkpoint "$PREV" --label expert --beta "$BETA" \
  --grasp-noise 0 --miss-first 1 --resume
if [ "$TALL_DAGGER" -gt 0 ]; then
  "$ASTRA" generate --suite "$TALL" --episodes "$TALL_DAGGER" --out "$WORK/dagger-tall" \
    --seed "${TALL_DAGGER_SEED:?TALL_DAGGER_SEED}" --policy astra --checkpoint "$PREV" \
    --label expert --beta "$BETA" --grasp-noise 0 --resume
fi
wait "$dart" || { echo "the DART generation failed: $WORK/dart.log" >&2; exit 1; }
trap - EXIT

stage "3. $FROM's checkpoint continued $EPOCHS epochs with $CONFIG on the new data"
if [ ! -f "$WORK/$NAME.json" ]; then
  if [ -f "$WORK/$NAME/last/state.json" ]; then start=(--resume); else start=(--init "$PREV"); fi
  data=(--data "$WORK/dart" --data "$WORK/dagger" --data "$WORK/dagger-miss")
  [ "$TALL_DART" -gt 0 ] && data+=(--data "$WORK/dart-tall")
  [ "$TALL_DAGGER" -gt 0 ] && data+=(--data "$WORK/dagger-tall")
  for d in ${MORE_DATA:-}; do data+=(--data "$d"); done
  "$ASTRA" train --config "$CONFIG" "${data[@]}" "${start[@]}" --out "$WORK/$NAME" \
    --epochs "$EPOCHS" --json > "$WORK/$NAME.json.tmp"
  mv "$WORK/$NAME.json.tmp" "$WORK/$NAME.json"
fi
EXPORT=$WORK/export-$NAME
[ -f "$EXPORT/model.safetensors" ] ||
  "$ASTRA" policy export --checkpoint "$WORK/$NAME/best" --out "$EXPORT" --f16

stage "4. validation (eval suite, seed 11) and selection (train suite, seed 1000) of $EXPORT"
eval_once() { # FILE ARGS...: astra eval ARGS --json into WORK/FILE-KEY.json (KEY: the round's
  # weights and the arguments, so a retrained round or another evaluation runs again); prints
  # the file. Inside $(...) errexit does not hold: every step checks itself, and a failed
  # evaluation leaves no file behind.
  local key f name=$1
  shift
  key=$( { cat "$EXPORT/model.safetensors"; echo "$*"; } | sha256sum | cut -c1-12) || return 1
  f="$WORK/$name-$key.json"
  if [ ! -f "$f" ]; then
    "$ASTRA" eval "$@" --json > "$f.tmp" && mv "$f.tmp" "$f" || { rm -f "$f.tmp"; return 1; }
  fi
  echo "$f"
}
val=$(eval_once "val11-$NAME" scenarios/suites/eval.toml --checkpoint "$EXPORT" \
  --episodes 40 --seed 11)
sel=$(eval_once "select-$NAME" "$SUITE" --split train --checkpoint "$EXPORT" --episodes 40 \
  --seed 1000)
# Reported beside the rule, not part of it: the tall seen objects (a diagnostic split).
tall=$(eval_once "tall11-$NAME" scenarios/suites/shape-scale.toml --split seen_tall \
  --checkpoint "$EXPORT" --episodes 40 --seed 11) || tall=
successes() { python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['overall']['successes'])" "$1"; }
v=$(successes "$val")
s=$(successes "$sel")
t=?
[ -n "$tall" ] && t=$(successes "$tall")
stage "$NAME: validation $v/320 (rule >= $VAL_MIN), selection $s/40 (rule >= $SEL_MIN); seen_tall $t/40"
# The verdict, for a script that runs this one (astra-small-3h.sh): "kept|not-kept V S VAL_MIN
# SEL_MIN EXPORT", written whole.
if [ "$v" -ge "$VAL_MIN" ] && [ "$s" -ge "$SEL_MIN" ]; then
  "$ASTRA" policy export --checkpoint "$WORK/$NAME/best" --out "$OUT" --f16 --name astra-small \
    --recipe "$RECIPE"
  stage "kept: $OUT"
  verdict=kept
else
  stage "not kept: $FROM's checkpoint stays"
  verdict=not-kept
fi
echo "$verdict $v $s $VAL_MIN $SEL_MIN $EXPORT" > "$WORK/$NAME.verdict.tmp"
mv "$WORK/$NAME.verdict.tmp" "$WORK/$NAME.verdict"
