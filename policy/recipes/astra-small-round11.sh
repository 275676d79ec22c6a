#!/usr/bin/env bash
# Round 11 of policy/checkpoints/astra-small/: round 10 (shipped in d70eb17) acts and is
# continued, as round 10 did with round 7 (astra-small-round10.sh): the states the shipped
# policy visits itself, its misses and its recoveries, labelled by the expert, beside fresh
# DART. About 1 h 30 min here (2 cores): about 30 min of data, 45 min of training (5 epochs;
# round 10's validation accuracy still rose at its last epoch), 5 min of validation,
# selection and the seen_tall diagnostic. Resumable and deterministic by its seeds (astra-small-next-round.sh).
#
#   bash policy/recipes/astra-small-round11.sh            # into work/astra-round11/
#
# DART (1200 episodes, seed 30) beside DAgger with round 10 acting (the expert's label
# executed in 20 % of the decisions; 800 episodes, seed 31) and 400 more whose first grasp is
# forced beside the object (seed 32), on the stretched training suite; round 10 continued for
# 5 epochs with policy/configs/astra-small-binned-fresh-all.toml on the new data only.
# The rule, fixed before any number of this round: kept when validation (the evaluation suite
# at seed 11, 40 per split; never the evaluation seeds) >= round 10's 276 + 8 = 284/320 and
# selection (the training suite at seed 1000) >= 36/40.
# ASTRA=PATH runs a binary built beforehand instead of building one.
set -euo pipefail
cd "$(dirname "$0")/../.."
WORK=${WORK:-work/astra-round11}
export WORK
FROM=d70eb17 NAME=r11 DART=1200 DART_SEED=30 DAGGER=800 DAGGER_SEED=31 MISSES=400 \
  MISS_SEED=32 TALL_DART=0 TALL_DAGGER=0 BETA=0.2 EPOCHS=5 CONFIG=policy/configs/astra-small-binned-fresh-all.toml \
  VAL_MIN=284 SEL_MIN=36 RECIPE="bash policy/recipes/astra-small-round11.sh (round 11 of $WORK)" \
  exec bash policy/recipes/astra-small-next-round.sh
