#!/usr/bin/env bash
# Round 10 of policy/checkpoints/astra-small/ (shipped in d70eb17, the built-in checkpoint until
# round 11), from the weights of the round it continues: round 7 (shipped in 870e684). This is
# how the shipped round 10 was made (work/astra-v12 on the machine that ran it, binary of
# 950cb3c; that script's folders were named dart4, dagger4, dagger4-miss and round7): the data
# of rounds 0-7 went with an earlier machine, so a round from a shipped checkpoint is the one
# that can be rerun from the repository alone. About 1 h 15 min here (2 cores): 28 min of data
# (DART beside DAgger), 36 min of training (4 epochs of 135 steps), 5 min of validation,
# selection and the seen_tall diagnostic. Resumable and deterministic by its seeds (astra-small-next-round.sh).
#
#   bash policy/recipes/astra-small-round10.sh            # into work/astra-round10/
#
# The round (policy/recipes/astra-small.sh stage 4g is the same in the from-scratch recipe):
# DART, the expert acting with 1 cm grasp noise (1200 episodes, seed 20), beside DAgger with
# round 7 acting (the expert's label executed in 20 % of the decisions; 800 episodes, seed 21)
# and 400 more whose first grasp is forced beside the object (seed 22), all on the stretched
# training suite; round 7 continued for 4 epochs with
# policy/configs/astra-small-binned-fresh-all.toml on the new data only (2400 trajectories).
# The rule, fixed before any number of this round: kept when validation >= round 7's 267 + 8 =
# 275/320 and selection >= 36/40 (the shipped round: 276/320 and 38/40).
# ASTRA=PATH runs a binary built beforehand instead of building one.
set -euo pipefail
cd "$(dirname "$0")/../.."
WORK=${WORK:-work/astra-round10}
export WORK
FROM=870e684 NAME=r10 DART=1200 DART_SEED=20 DAGGER=800 DAGGER_SEED=21 MISSES=400 \
  MISS_SEED=22 TALL_DART=0 TALL_DAGGER=0 BETA=0.2 EPOCHS=4 CONFIG=policy/configs/astra-small-binned-fresh-all.toml \
  VAL_MIN=275 SEL_MIN=36 RECIPE="bash policy/recipes/astra-small-round10.sh (round 10 of $WORK)" \
  exec bash policy/recipes/astra-small-next-round.sh
