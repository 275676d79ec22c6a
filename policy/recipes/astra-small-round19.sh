#!/usr/bin/env bash
# Round 19 of policy/checkpoints/astra-small/: round 18 (astra-small-round18.sh: round 16z on
# data with the tall-object labels fixed) acts on the usual training suite and is continued on
# that and round 18's tall data. Round 18 lifts the bottle (validation seed 12: unseen_shape
# 65 -> 73 of 100, planning failures 10 -> 3 of 800) but takes more wrong objects (23 -> 43 of
# 800; the spatula 17 of 100): its 2700 episodes were 1200 from the tall suite and none of the
# earlier rounds' (their labels are the old ones). Here the usual suite is the larger part
# again, with the fixed labels.
# Run round 18 first (its export acts and is continued):
#   bash policy/recipes/astra-small-round18.sh
#   bash policy/recipes/astra-small-round19.sh            # into work/astra-round19/
# DART 1200 (seed 78) beside DAgger with round 18 acting (the expert's label executed in 20 %
# of the decisions): 800 (seed 79) and 400 forced misses (seed 80), on the usual training
# suite; round 18 continued 4 epochs on those 2400 and round 18's 1200 tall episodes
# (MORE_DATA).
# The rule, fixed before any number of this round: a candidate when validation (the
# evaluation suite at seed 11, 40 per split) >= round 16z's 295/320 and selection (the
# training suite at seed 1000) >= 36/40 (then exported to work/astra-round19/astra-small); it
# ships when on validation seed 12 (100 per split) it beats round 16z's 740/800 by >= 16.
# Never the evaluation seeds. About 1 h here (2 cores). Resumable and deterministic by its
# seeds (astra-small-next-round.sh). ASTRA=PATH runs a binary built beforehand.
set -euo pipefail
cd "$(dirname "$0")/../.."
WORK=${WORK:-work/astra-round19}
R18=${R18:-work/astra-round18}
[ -f "$R18/export-r18/model.safetensors" ] || {
  echo "$R18/export-r18: run round 18 first (see this script's header)" >&2
  exit 2
}
export WORK
FROM="round 18 ($R18/export-r18)" FROM_DIR=$R18/export-r18 NAME=r19 \
  DART=1200 DART_SEED=78 DAGGER=800 DAGGER_SEED=79 MISSES=400 MISS_SEED=80 \
  TALL_DART=0 TALL_DAGGER=0 BETA=0.2 EPOCHS=4 MORE_DATA="$R18/dart-tall $R18/dagger-tall" \
  CONFIG=policy/configs/astra-small-binned-fresh-all-copy-grasp-z.toml \
  VAL_MIN=295 SEL_MIN=36 RECIPE="bash policy/recipes/astra-small-round19.sh (round 19 of $WORK)" \
  exec bash policy/recipes/astra-small-next-round.sh
