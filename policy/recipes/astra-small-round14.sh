#!/usr/bin/env bash
# Round 14 of policy/checkpoints/astra-small/: round 12 trained longer. Rounds 11, 12 and 13
# (round 10 continued 5 epochs on 2400-3600 new trajectories) all stopped at 272-275/320 on
# validation against round 10's 276, and the validation accuracy still rose at every last
# epoch (x/y/z 0.814/0.821/0.751 after round 12's fifth). This is round 12 (its data, the same
# seeds and counts; where WORK already holds them they are not generated again, e.g. after
#   mkdir -p work/astra-round14 && cp -al work/astra-round12/{from,dart,dart-tall,dagger,dagger-miss,dagger-tall} work/astra-round14/
# as the round that ran was started; its configuration policy/configs/astra-small-binned-fresh-all.toml)
# with 8 epochs instead of 5, so that round 12 against round 14 is the effect of the length.
# About 1 h 20 min of training here (2 cores), 2 h 10 min with the data to generate. Resumable
# and deterministic by its seeds (astra-small-next-round.sh).
#
#   bash policy/recipes/astra-small-round14.sh            # into work/astra-round14/
#
# The rule, fixed before any number of this round: kept when validation (the evaluation suite
# at seed 11, 40 per split; never the evaluation seeds) >= round 10's 276 + 8 = 284/320 and
# selection (the training suite at seed 1000) >= 36/40.
# ASTRA=PATH runs a binary built beforehand instead of building one.
set -euo pipefail
cd "$(dirname "$0")/../.."
WORK=${WORK:-work/astra-round14}
export WORK
FROM=d70eb17 NAME=r14 DART=1200 DART_SEED=30 DAGGER=800 DAGGER_SEED=31 MISSES=400 \
  MISS_SEED=32 BETA=0.2 TALL_DART=600 TALL_DART_SEED=43 TALL_DAGGER=600 TALL_DAGGER_SEED=44 EPOCHS=8 \
  CONFIG=policy/configs/astra-small-binned-fresh-all.toml VAL_MIN=284 SEL_MIN=36 \
  RECIPE="bash policy/recipes/astra-small-round14.sh (round 14 of $WORK)" \
  exec bash policy/recipes/astra-small-next-round.sh
