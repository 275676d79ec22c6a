#!/usr/bin/env bash
# Round 17 of policy/checkpoints/astra-small/: round 16z (round 10 continued with copy heads
# that point at grasp_z, astra-small-round16.sh with NAME=r16z) acts on the tall training suite
# and is continued there. With its grasp height right on a bottle (the copy head), round 16z's
# next failure is the phase: holding the bottle with the hand at 12.5-14.5 cm, the height it
# releases small things from, it opens instead of lifting (and the planner refuses a release
# with the bottle standing on the table), 7 of unseen_shape's 36 failures in 100 validation
# episodes. The tall suite's stretched boxes put the hand high while holding in the training
# data, with the expert's labels to lift (they were not: the labeller opened the hand there
# until ee5face; BENCHMARKS.md "The tall-object labels", round 18).
# Run round 16z first (its export is this round's start):
#   NAME=r16z CONFIG=policy/configs/astra-small-binned-fresh-all-copy-grasp-z.toml \
#     bash policy/recipes/astra-small-round16.sh
#   bash policy/recipes/astra-small-round17.sh            # into work/astra-round17/
# About 1 h here (2 cores): about 30 min of data, 20 min of training (4 epochs on the new data
# and round 16's 2400 episodes), 5 min of validation and selection. Resumable and
# deterministic by its seeds (astra-small-next-round.sh).
#
# DART 600 (seed 63) and 600 on the tall suite (seed 64) beside DAgger with round 16z acting
# (the expert's label executed in 20 % of the decisions): 600 (seed 65), 300 forced misses
# (seed 66) and 600 on the tall suite (seed 67); round 16z continued for 4 epochs on those 2700
# and round 16's 2400 (MORE_DATA).
# The rule, fixed before any number of this round: kept when validation (the evaluation suite
# at seed 11, 40 per split; never the evaluation seeds) >= round 10's 289 on this simulator +
# 8 = 297/320 and selection (the training suite at seed 1000) >= 36/40.
# ASTRA=PATH runs a binary built beforehand instead of building one.
set -euo pipefail
cd "$(dirname "$0")/../.."
WORK=${WORK:-work/astra-round17}
R16=${R16:-work/astra-round16}
[ -f "$R16/export-r16z/model.safetensors" ] || {
  echo "$R16/export-r16z: run round 16z first (see this script's header)" >&2
  exit 2
}
export WORK
FROM="round 16z ($R16/export-r16z)" FROM_DIR=$R16/export-r16z NAME=r17 \
  DART=600 DART_SEED=63 TALL_DART=600 TALL_DART_SEED=64 DAGGER=600 DAGGER_SEED=65 \
  MISSES=300 MISS_SEED=66 TALL_DAGGER=600 TALL_DAGGER_SEED=67 BETA=0.2 EPOCHS=4 \
  MORE_DATA="$R16/dart $R16/dagger $R16/dagger-miss" \
  CONFIG=policy/configs/astra-small-binned-fresh-all-copy-grasp-z.toml \
  VAL_MIN=297 SEL_MIN=36 RECIPE="bash policy/recipes/astra-small-round17.sh (round 17 of $WORK)" \
  exec bash policy/recipes/astra-small-next-round.sh
