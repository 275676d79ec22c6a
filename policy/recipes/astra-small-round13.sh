#!/usr/bin/env bash
# Round 13 of policy/checkpoints/astra-small/: round 12 with the object's centre height no
# longer binned into the z table (policy/configs/astra-small-binned-grasp-z.toml, whose header
# gives the diagnosis: the centre's and the grasp's rows of the z table summed in a tall
# object's token pull the tied z head between them, 2-3 cm low). Everything else is round 12's:
# its data (the same seeds and counts; where WORK already holds them they are not generated
# again, e.g. after
#   mkdir -p work/astra-round13 && cp -al work/astra-round12/{from,dart,dart-tall,dagger,dagger-miss,dagger-tall} work/astra-round13/
# as the round that ran was started), round 10's weights continued 5 epochs on them, so that
# round 12 against round 13 is the effect of the change.
# About 2 h here (2 cores) with the data to generate, 1 h without. Resumable and deterministic
# by its seeds (astra-small-next-round.sh).
#
#   bash policy/recipes/astra-small-round13.sh            # into work/astra-round13/
#
# The rule, fixed before any number of this round: kept when validation (the evaluation suite
# at seed 11, 40 per split; never the evaluation seeds) >= round 10's 276 + 8 = 284/320 and
# selection (the training suite at seed 1000) >= 36/40.
# ASTRA=PATH runs a binary built beforehand instead of building one.
set -euo pipefail
cd "$(dirname "$0")/../.."
WORK=${WORK:-work/astra-round13}
export WORK
FROM=d70eb17 NAME=r13 DART=1200 DART_SEED=30 DAGGER=800 DAGGER_SEED=31 MISSES=400 \
  MISS_SEED=32 BETA=0.2 TALL_DART=600 TALL_DART_SEED=43 TALL_DAGGER=600 TALL_DAGGER_SEED=44 EPOCHS=5 \
  CONFIG=policy/configs/astra-small-binned-grasp-z.toml VAL_MIN=284 SEL_MIN=36 \
  RECIPE="bash policy/recipes/astra-small-round13.sh (round 13 of $WORK)" \
  exec bash policy/recipes/astra-small-next-round.sh
