#!/usr/bin/env bash
# Round 15 of policy/checkpoints/astra-small/: round 10 (shipped in d70eb17) acts and is
# continued, on the simulator with rolling resistance (1020667), with fresh words twice as
# often (policy/configs/astra-small-binned-fresh-more.toml: an unknown kind word on a flat bar
# took the wrong object in 18 of 30 episodes, BENCHMARKS.md "Unknown words on flat objects").
# About 1 h 15 min here (2 cores): about 30 min of data, 35 min of training (4 epochs), 5 min
# of validation, selection and the seen_tall diagnostic. Resumable and deterministic by its
# seeds (astra-small-next-round.sh).
#
#   bash policy/recipes/astra-small-round15.sh            # into work/astra-round15/
#
# DART (1200 episodes, seed 50) beside DAgger with round 10 acting (the expert's label executed
# in 20 % of the decisions; 800 episodes, seed 51) and 400 more whose first grasp is forced
# beside the object (seed 52), on the stretched training suite; round 10 continued for 4 epochs
# with the fresh-more configuration on the new data only.
# The rule, fixed before any number of this round: kept when validation (the evaluation suite
# at seed 11, 40 per split; never the evaluation seeds) >= round 10's 281 on this simulator +
# 8 = 289/320 and selection (the training suite at seed 1000) >= 36/40.
# ASTRA=PATH runs a binary built beforehand instead of building one.
set -euo pipefail
cd "$(dirname "$0")/../.."
WORK=${WORK:-work/astra-round15}
export WORK
FROM=d70eb17 NAME=r15 DART=1200 DART_SEED=50 DAGGER=800 DAGGER_SEED=51 MISSES=400 \
  MISS_SEED=52 TALL_DART=0 TALL_DAGGER=0 BETA=0.2 EPOCHS=4 CONFIG=policy/configs/astra-small-binned-fresh-more.toml \
  VAL_MIN=289 SEL_MIN=36 RECIPE="bash policy/recipes/astra-small-round15.sh (round 15 of $WORK)" \
  exec bash policy/recipes/astra-small-next-round.sh
