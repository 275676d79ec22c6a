#!/usr/bin/env bash
# The recipe of the shipped checkpoint policy/checkpoints/astra-small/: data, training,
# selection and export, from a fresh clone on a 2-core machine (stages 1-4d about 3.5 h here:
# at e53f223, with the distractors in view, 20 min of DART data and 3 of forced misses, 26 min
# of round 0, 4 of DAgger data, 13 of round 1, 5 of selection runs; at 7452c63 40 min of round
# 2 and 2 of its selection run; rounds 3 and 4 about 45 min each beside other work, round 5's
# DAgger data 10 min and its training about 65 min; stages 4e-4g about 3.5 h more: round 6
# about 40 min, round 7 about 1 h 30 min, round 10 about 1 h 15 min; so about 7 h in all, more
# than the 3 h issue 13 asks for: the chain has never been run from scratch in one go, each
# round was run on the last one's weights). Every stage is resumable and
# deterministic by its seed: rerun the script after an interruption and it continues where it
# stopped (finished stages are skipped, an interrupted one resumes).
#
#   bash policy/recipes/astra-small.sh              # everything, into work/astra-small/
#   WORK=/tmp/r DAGGER=0 bash policy/recipes/astra-small.sh   # round 0 only
#
# Stages:
#  1. DART demonstrations: the scripted expert acts with 1 cm of grasp noise and every
#     visited observation is labelled with the expert's clean keypose (`--label expert`,
#     `Expert::label`), so the data covers the states small errors lead to and the targets say
#     how to get back; plus episodes whose first grasp is forced beside the object
#     (`--miss-first 1`), labelled the same way: the recovery from a miss.
#  2. Astra-small with binned positions, tied heads and smoothed targets
#     (policy/configs/astra-small-binned.toml, or CONFIG=FILE: e.g. its variant with
#     augmentation, astra-small-binned-augment.toml) trained on both: round 0. Its best/ is the
#     epoch with the best validation accuracy (10 % of the trajectories held out; never the
#     evaluation seeds).
#  3. DAgger (DAGGER=N episodes, default 500; 0 skips it): round 0 acts (the expert's label
#     executed in a share BETA of the decisions), the
#     expert labels every observation it visits; and DAGGER_MISSES more (default 0; tried with
#     150 and two more height features, worse: BENCHMARKS.md "third round") where round 0's
#     first grasp is forced beside the object, so that the learner's own recoveries are
#     labelled too; round 1 trains on all the datasets,
#     warm-started from round 0; the round with the higher success on held-out seeds of the
#     training suite (seed 1000, SELECT episodes; never the evaluation seeds) is kept.
#  4. Round 2 (R2_EPOCHS=N, default 8 as for the shipped checkpoint; 0 skips it; the second
#     round's recipe used 6) continues the selected round for N more
#     epochs on all the data (DART, misses, DAgger), warm-started with a fresh learning-rate
#     schedule; kept when it does better on the same selection seeds (the shipped one: round 1
#     17/40, round 2 25/40). The model is underfit after rounds 0-1 (about 1000 optimiser
#     steps): more steps are what helped.
#  4b. Round 3 (R3_EPOCHS=N, default 8; 0 skips it): where round 2 was kept, it is continued
#     the same way for N more epochs, kept when better on the selection seeds (work/astra-v7:
#     round 2 19/40, round 3 29/40 on the training suite's seeds since 4b1cc61).
#  4c. Round 4 (R4_EPOCHS=N, default 8; 0 skips it): where round 3 was kept, it is continued
#     for N more epochs with fresh words (R4_CONFIG, default
#     policy/configs/astra-small-binned-fresh.toml: a named kind or colour word replaced by a
#     fresh random vector with probability 0.2, the words no training prompt names always
#     fresh, their rows redrawn at the warm start), kept when better on the selection seeds
#     (the shipped checkpoint is round 4 of work/astra-v7's data: round 3 29/40, round 4
#     36/40; the plain configuration continued the same way 33/40).
#  4d. Round 5 (R5_EPOCHS=N, default 8; 0 skips it): where round 4 was kept, a second DAgger
#     round with round 4 acting (its f16 export, as shipped): DAGGER2 episodes (default 600,
#     seed 4) and DAGGER2_MISSES (default 300, seed 5) whose first grasp is forced beside the
#     object, labelled by the expert (beta BETA, no grasp noise); round 4 continued for N
#     epochs with R4_CONFIG on all the data, kept when better on the selection seeds (the
#     shipped checkpoint is round 5 of work/astra-v10: round 4 36/40, round 5 39/40;
#     validation, the evaluation suite at seed 11, 217/320 and 236/320).
#  4e. Round 6 (R6_EPOCHS=N, default 4; 0 skips it): where round 5 was kept, it is continued
#     for N epochs with R6_CONFIG (default policy/configs/astra-small-binned-fresh-distractors.toml:
#     fresh words on the distractors too), kept when its validation (the evaluation suite at
#     seed 11, 40 per split: never the evaluation seeds) is higher and its selection at most 3
#     below (round 5 236/320 and 39/40, round 6 239/320 and 38/40;
#     the same 4 epochs with R4_CONFIG, the control, 236/320 and 40/40).
#  4f. Round 7 (R7_EPOCHS=N, default 6; 0 skips it): where round 6 was kept, DART (DART3,
#     default 600, seed 8) and DAgger with round 6 acting (DAGGER3, default 600, seed 6, and
#     DAGGER3_MISSES, default 300, seed 7, forced misses) on the training suite with its height
#     jitter (`stretch`: boxes up to three times their narrower side, since ee8ef03); round 6
#     continued for N epochs with R6_CONFIG on all the data, kept when its validation is at
#     least 8 higher (about one binomial sd) and its selection at most 3 below (round 6
#     239/320 and 35/40 on the stretched suite, round 7, shipped until round 10, 267/320 and
#     38/40; work/astra-v11 on the machine that ran it, work/bin/r7.sh, the same commands).
#  4g. Round 10 (R10_EPOCHS=N, default 4; 0 skips it): where round 7 was kept, DART (DART4,
#     default 1200, seed 20) beside DAgger with round 7 acting (DAGGER4, default 800, seed 21,
#     and DAGGER4_MISSES, default 400, seed 22, forced misses) on the stretched training suite;
#     round 7 continued for N epochs with R10_CONFIG (default
#     policy/configs/astra-small-binned-fresh-all.toml: whole prompts of fresh words in a share
#     0.2 of the trajectories) on the new data only, kept when its validation is at least 8
#     higher and its selection rate at least 0.9 (36/40 at the default SELECT) (the shipped checkpoint: round 7 267/320 and
#     38/40, round 10 276/320 and 38/40). Rounds 8 and 9 were fresh_all on the old data only
#     (validation 272/320, not kept; BENCHMARKS.md). policy/recipes/astra-small-round10.sh runs
#     this stage from the shipped round 7's weights, which is how the shipped round 10 was made.
#     Later rounds start from the shipped checkpoint (policy/recipes/astra-small-next-round.sh):
#     round 11 (astra-small-round11.sh, round 10 acting, the same recipe) was not kept
#     (validation 274/320); round 12 (astra-small-round12.sh) adds tall objects
#     (scenarios/suites/train-tall.toml).
#  5. Export in half precision to OUT (policy/checkpoints/astra-small).
# Since ee8ef03 the training suite stretches boxes in height (`stretch`), so a run from scratch
# draws every stage's data from the stretched suite; the shipped rounds 0-6 had none.
# Every episode of data generation and selection runs its motions through the Controller (the
# only runner since cf11865), on the training split whose distractors carry only the words its
# tasks name (since 4b1cc61). The shipped checkpoint's data were generated open loop with the
# old training split: `git checkout ec1c1d8` and this script (its RUNNER=open-loop default)
# reproduce them and its rounds 0-2 (WORK=work/astra-v7); its rounds 3 to 7 (stages 4b to 4f
# here, which that commit lacks) then by hand, at HEAD (whose `generate --resume`
# refuses open-loop data):
#   astra train --config policy/configs/astra-small-binned.toml --data work/astra-v7/dart0 \
#     --data work/astra-v7/miss0 --data work/astra-v7/dagger1 --init work/astra-v7/r2/best \
#     --out work/astra-v7/r3 --epochs 8
#   astra train --config policy/configs/astra-small-binned-fresh.toml --data work/astra-v7/dart0 \
#     --data work/astra-v7/miss0 --data work/astra-v7/dagger1 --init work/astra-v7/r3/best \
#     --out work/astra-v7/r4 --epochs 8
#   astra policy export --checkpoint work/astra-v7/r4/best --out work/astra-v7/export-r4 --f16
#   astra generate --suite scenarios/suites/train.toml --episodes 600 --out work/astra-v7/dagger2 \
#     --seed 4 --policy astra --checkpoint work/astra-v7/export-r4 --label expert --beta 0.2 \
#     --grasp-noise 0
#   (the same with --episodes 300 --out work/astra-v7/dagger2-miss --seed 5 --miss-first 1)
#   astra train --config policy/configs/astra-small-binned-fresh.toml --data work/astra-v7/dart0 \
#     --data work/astra-v7/miss0 --data work/astra-v7/dagger1 --data work/astra-v7/dagger2 \
#     --data work/astra-v7/dagger2-miss --init work/astra-v7/r4/best --out work/astra-v7/r5 \
#     --epochs 8
#   astra train --config policy/configs/astra-small-binned-fresh-distractors.toml (the same
#     --data) --init work/astra-v7/r5/best --out work/astra-v7/r6 --epochs 4
#   (the dagger2 data come from the training suite before its height jitter: use
#   `git show ee8ef03^:scenarios/suites/train.toml > /tmp/train-r5.toml` as --suite there)
#   round 7: the three `generate` commands of stage 4f with --checkpoint <round 6's f16 export>
#     into dart3, dagger3, dagger3-miss (at ee8ef03 or later), then
#   astra train --config policy/configs/astra-small-binned-fresh-distractors.toml (round 6's
#     --data, plus --data dart3 --data dagger3 --data dagger3-miss) --init work/astra-v7/r6/best \
#     --out work/astra-v7/r7 --epochs 6
# At HEAD from scratch the script gave a much weaker round 1 (6/40 on the selection seeds
# against 20/40; BENCHMARKS.md "sixth round"): it is not yet the recipe of a checkpoint that
# ships.
# ASTRA=PATH runs a binary built beforehand instead of building one (a long run that must not
# pick up a rebuild of the working tree half-way).
# Evaluation is not part of the recipe (BENCHMARKS.md): astra eval scenarios/suites/eval.toml.
set -euo pipefail
cd "$(dirname "$0")/../.."

WORK=${WORK:-work/astra-small}
DEMOS=${DEMOS:-1200}
MISSES=${MISSES:-300}
NOISE=${NOISE:-0.01}
EPOCHS=${EPOCHS:-8}
DAGGER=${DAGGER:-500}
DAGGER_MISSES=${DAGGER_MISSES:-0}
R1_EPOCHS=${R1_EPOCHS:-3}
R2_EPOCHS=${R2_EPOCHS:-8}
R3_EPOCHS=${R3_EPOCHS:-8}
R4_EPOCHS=${R4_EPOCHS:-8}
R4_CONFIG=${R4_CONFIG:-policy/configs/astra-small-binned-fresh.toml}
R5_EPOCHS=${R5_EPOCHS:-8}
DAGGER2=${DAGGER2:-600}
DAGGER2_MISSES=${DAGGER2_MISSES:-300}
R6_EPOCHS=${R6_EPOCHS:-4}
R6_CONFIG=${R6_CONFIG:-policy/configs/astra-small-binned-fresh-distractors.toml}
R7_EPOCHS=${R7_EPOCHS:-6}
R10_EPOCHS=${R10_EPOCHS:-4}
R10_CONFIG=${R10_CONFIG:-policy/configs/astra-small-binned-fresh-all.toml}
DART4=${DART4:-1200}
DAGGER4=${DAGGER4:-800}
DAGGER4_MISSES=${DAGGER4_MISSES:-400}
DART3=${DART3:-600}
DAGGER3=${DAGGER3:-600}
DAGGER3_MISSES=${DAGGER3_MISSES:-300}
BETA=${BETA:-0.2}
SELECT=${SELECT:-40}
CONFIG=${CONFIG:-policy/configs/astra-small-binned.toml}
SUITE=scenarios/suites/train.toml
OUT=${OUT:-policy/checkpoints/astra-small}
mkdir -p "$WORK"

if [ -z "${ASTRA:-}" ]; then
  cargo build --release
  ASTRA=./target/release/astra
fi

stage() { echo "== $(date -u +%H:%M:%S) $*" >&2; }

train() { # OUT EPOCHS INIT|- DATA...
  local out=$1 epochs=$2 init=$3; shift 3
  [ -f "$out.json" ] && return 0
  local args=()
  for d in "$@"; do args+=(--data "$d"); done
  if [ -f "$out/last/state.json" ]; then
    args+=(--resume)
  elif [ "$init" != - ]; then
    args+=(--init "$init")
  fi
  "$ASTRA" train --config "$CONFIG" "${args[@]}" --out "$out" --epochs "$epochs" --json > "$out.json.tmp"
  mv "$out.json.tmp" "$out.json"
}

select_rate() { # ROUND: success rate of ROUND/best on the selection seeds
  # Cached by the suite file's and the weights' content: a changed suite or a retrained round
  # is evaluated again. (Inside $(...) errexit does not hold: every step checks itself, so a
  # failed evaluation leaves no cache file behind.)
  local key f
  key=$(cat "$SUITE" "$WORK/$1/best/model.safetensors" | sha256sum | cut -c1-12) || return 1
  f="$WORK/select-$1-$key.json"
  if [ ! -f "$f" ]; then
    "$ASTRA" eval "$SUITE" --checkpoint "$WORK/$1/best" --episodes "$SELECT" --seed 1000 \
      --json > "$f.tmp" && mv "$f.tmp" "$f" || { rm -f "$f.tmp"; return 1; }
  fi
  python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['overall']['success_rate'])" "$f"
}

keep_if_better() { # OLD NEW: NEW becomes $best when its selection rate beats OLD's
  local a b
  a=$(select_rate "$1"); b=$(select_rate "$2")
  echo "selection (train suite, seed 1000, $SELECT episodes): $1 $a, $2 $b" >&2
  if python3 -c "import sys; sys.exit(0 if float(sys.argv[1]) > float(sys.argv[2]) else 1)" "$b" "$a"; then
    best=$2
  fi
}

validate() { # ROUND: validation successes (evaluation suite, seed 11, 40 per split; never the
  # evaluation seeds), cached like select_rate's
  local key f
  key=$(cat scenarios/suites/eval.toml "$WORK/$1/best/model.safetensors" | sha256sum | cut -c1-12) ||
    return 1
  f="$WORK/val11-$1-$key.json"
  if [ ! -f "$f" ]; then
    "$ASTRA" eval scenarios/suites/eval.toml --checkpoint "$WORK/$1/best" --episodes 40 \
      --seed 11 --json > "$f.tmp" && mv "$f.tmp" "$f" || { rm -f "$f.tmp"; return 1; }
  fi
  python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['overall']['successes'])" "$f"
}

keep_if_validated() { # OLD NEW MARGIN FLOOR: NEW becomes $best when its validation is at least
  # OLD's + MARGIN and its selection rate at least FLOOR (a rate, e.g. 0.9 = 36/40; -3: OLD's
  # rate less 3 episodes' worth)
  local so sn vo vn floor
  so=$(select_rate "$1"); sn=$(select_rate "$2"); vo=$(validate "$1"); vn=$(validate "$2")
  echo "selection: $1 $so, $2 $sn; validation (eval suite, seed 11): $1 $vo, $2 $vn" >&2
  floor=$4
  [ "$floor" = -3 ] && floor=$(python3 -c "import sys; print(float(sys.argv[1]) - 3 / $SELECT)" "$so")
  if python3 -c "import sys; vo, vn, sn, f, m = map(float, sys.argv[1:]); sys.exit(0 if vn >= vo + m and sn >= f else 1)" "$vo" "$vn" "$sn" "$floor" "$3"; then
    best=$2
  fi
}

dagger() { # ROUND OUT EPISODES SEED [MISS_FIRST]: DAgger data with ROUND's f16 export acting (as
  # it ships), the expert's label executed in a share BETA of the decisions, expert labels
  [ -f "$WORK/export-$1/model.safetensors" ] ||
    "$ASTRA" policy export --checkpoint "$WORK/$1/best" --out "$WORK/export-$1" --f16
  "$ASTRA" generate --suite "$SUITE" --episodes "$3" --out "$WORK/$2" --seed "$4" \
    --policy astra --checkpoint "$WORK/export-$1" --label expert --beta "$BETA" --grasp-noise 0 \
    --miss-first "${5:-0}" --resume
}

stage "1. DART demonstrations ($DEMOS episodes, $NOISE m grasp noise) and $MISSES with a forced first miss"
"$ASTRA" generate --suite "$SUITE" --episodes "$DEMOS" --out "$WORK/dart0" --seed 0 \
  --label expert --grasp-noise "$NOISE" --resume
"$ASTRA" generate --suite "$SUITE" --episodes "$MISSES" --out "$WORK/miss0" --seed 2 \
  --label expert --grasp-noise "$NOISE" --miss-first 1 --resume

stage "2. round 0: $CONFIG, $EPOCHS epochs"
train "$WORK/r0" "$EPOCHS" - "$WORK/dart0" "$WORK/miss0"
best=r0

if [ "$DAGGER" -gt 0 ]; then
  stage "3. DAgger round 1: $DAGGER episodes of round 0, beta $BETA"
  "$ASTRA" generate --suite "$SUITE" --episodes "$DAGGER" --out "$WORK/dagger1" --seed 1 \
    --policy astra --checkpoint "$WORK/r0/best" --label expert --beta "$BETA" --grasp-noise 0 \
    --resume
  dagger=("$WORK/dagger1")
  if [ "$DAGGER_MISSES" -gt 0 ]; then
    "$ASTRA" generate --suite "$SUITE" --episodes "$DAGGER_MISSES" --out "$WORK/dagger1-miss" \
      --seed 3 --policy astra --checkpoint "$WORK/r0/best" --label expert --beta "$BETA" \
      --grasp-noise 0 --miss-first 1 --resume
    dagger+=("$WORK/dagger1-miss")
  fi
  train "$WORK/r1" "$R1_EPOCHS" "$WORK/r0/best" "$WORK/dart0" "$WORK/miss0" "${dagger[@]}"
  keep_if_better r0 r1
fi

if [ "$R2_EPOCHS" -gt 0 ]; then
  # DAgger data is used if round 1 ran.
  data=("$WORK/dart0" "$WORK/miss0")
  [ "$DAGGER" -gt 0 ] && data+=("${dagger[@]}")
  stage "4. round 2: $best continued for $R2_EPOCHS epochs (a fresh learning-rate schedule)"
  train "$WORK/r2" "$R2_EPOCHS" "$WORK/$best/best" "${data[@]}"
  keep_if_better "$best" r2
fi

if [ "$R3_EPOCHS" -gt 0 ] && [ "$best" = r2 ]; then
  # The model is still underfit after round 2: one more fresh schedule on the same data.
  stage "4b. round 3: r2 continued for $R3_EPOCHS epochs (a fresh learning-rate schedule)"
  train "$WORK/r3" "$R3_EPOCHS" "$WORK/r2/best" "${data[@]}"
  keep_if_better r2 r3
fi

if [ "$R4_EPOCHS" -gt 0 ] && [ "$best" = r3 ]; then
  # Now that positions are copied well, the word matching: round 3 continued with fresh words
  # (R4_CONFIG; its warm start redraws the rows of the words no training prompt names).
  stage "4c. round 4: r3 continued for $R4_EPOCHS epochs with $R4_CONFIG"
  CONFIG="$R4_CONFIG" train "$WORK/r4" "$R4_EPOCHS" "$WORK/r3/best" "${data[@]}"
  keep_if_better r3 r4
fi

if [ "$R5_EPOCHS" -gt 0 ] && [ "$best" = r4 ]; then
  # DAgger again, now with the learner that matches words: its own states and recoveries.
  stage "4d. round 5: DAgger with r4 ($DAGGER2 + $DAGGER2_MISSES forced misses), r4 continued for $R5_EPOCHS epochs"
  dagger r4 dagger2 "$DAGGER2" 4
  dagger r4 dagger2-miss "$DAGGER2_MISSES" 5 1
  data+=("$WORK/dagger2" "$WORK/dagger2-miss")
  CONFIG="$R4_CONFIG" train "$WORK/r5" "$R5_EPOCHS" "$WORK/r4/best" "${data[@]}"
  keep_if_better r4 r5
fi

if [ "$R6_EPOCHS" -gt 0 ] && [ "$best" = r5 ]; then
  stage "4e. round 6: r5 continued for $R6_EPOCHS epochs with $R6_CONFIG"
  CONFIG="$R6_CONFIG" train "$WORK/r6" "$R6_EPOCHS" "$WORK/r5/best" "${data[@]}"
  keep_if_validated r5 r6 1 -3
fi

if [ "$R7_EPOCHS" -gt 0 ] && [ "$best" = r6 ]; then
  # Taller objects: train.toml's height jitter (`stretch`) puts boxes up to 3x their narrower
  # side in the data, DART and DAgger with round 6 acting on it; round 6 continued on all.
  stage "4f. round 7: DART ($DART3) and DAgger with r6 ($DAGGER3 + $DAGGER3_MISSES) on the stretched suite, r6 continued for $R7_EPOCHS epochs"
  "$ASTRA" generate --suite "$SUITE" --episodes "$DART3" --out "$WORK/dart3" --seed 8 \
    --label expert --grasp-noise "$NOISE" --resume
  dagger r6 dagger3 "$DAGGER3" 6
  dagger r6 dagger3-miss "$DAGGER3_MISSES" 7 1
  data+=("$WORK/dart3" "$WORK/dagger3" "$WORK/dagger3-miss")
  CONFIG="$R6_CONFIG" train "$WORK/r7" "$R7_EPOCHS" "$WORK/r6/best" "${data[@]}"
  # Kept only with a margin: 8 more validation successes (about one binomial sd).
  keep_if_validated r6 r7 8 -3
fi

if [ "$R10_EPOCHS" -gt 0 ] && [ "$best" = r7 ]; then
  # Round 7's own states: DAgger with it acting (and its forced misses) beside fresh DART, on
  # the stretched suite; round 7 continued on the new data with whole prompts of fresh words.
  stage "4g. round 10: DART ($DART4) and DAgger with r7 ($DAGGER4 + $DAGGER4_MISSES), r7 continued for $R10_EPOCHS epochs with $R10_CONFIG on them"
  "$ASTRA" generate --suite "$SUITE" --episodes "$DART4" --out "$WORK/dart4" --seed 20 \
    --label expert --grasp-noise "$NOISE" --resume
  dagger r7 dagger4 "$DAGGER4" 21
  dagger r7 dagger4-miss "$DAGGER4_MISSES" 22 1
  CONFIG="$R10_CONFIG" train "$WORK/r10" "$R10_EPOCHS" "$WORK/r7/best" \
    "$WORK/dart4" "$WORK/dagger4" "$WORK/dagger4-miss"
  keep_if_validated r7 r10 8 0.9
fi

stage "5. export $best to $OUT (f16)"
"$ASTRA" policy export --checkpoint "$WORK/$best/best" --out "$OUT" --f16 \
  --recipe "bash policy/recipes/astra-small.sh (round $best of $WORK)"
