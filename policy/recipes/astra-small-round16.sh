#!/usr/bin/env bash
# Round 16 of policy/checkpoints/astra-small/: round 10 (shipped in d70eb17) acts and is
# continued with copy heads (policy/configs/astra-small-binned-fresh-all-copy.toml: a pointer
# over the object tokens beside each classifier, so the grasp height is the target's grasp_z
# whatever its bin; unseen_shape's bottles closed 2-5 cm low). Rounds 11-15 (round 10 continued
# on new data without them) all stayed at or below round 10 on validation; NAME=r16-plain with
# CONFIG=policy/configs/astra-small-binned-fresh-all.toml on the same WORK is this round
# without copy heads (the same data: the control), and NAME=r16z with
# CONFIG=policy/configs/astra-small-binned-fresh-all-copy-grasp-z.toml the z copy head without
# the centre height (copy_exclude = [6]):
#   NAME=r16z CONFIG=policy/configs/astra-small-binned-fresh-all-copy-grasp-z.toml \
#     bash policy/recipes/astra-small-round16.sh
# About 1 h here (2 cores): about 30 min of data, 15-20 min of training (4 epochs), 5 min of
# validation and selection. Resumable and deterministic by its seeds
# (astra-small-next-round.sh).
#
#   bash policy/recipes/astra-small-round16.sh            # into work/astra-round16/
#
# DART (1200 episodes, seed 60) beside DAgger with round 10 acting (the expert's label executed
# in 20 % of the decisions; 800 episodes, seed 61) and 400 more whose first grasp is forced
# beside the object (seed 62), on the stretched training suite; round 10 continued for 4 epochs
# on the new data only.
# The rule, fixed before any number of this round: kept when validation (the evaluation suite
# at seed 11, 40 per split; never the evaluation seeds) >= round 10's 289 on this simulator +
# 8 = 297/320 and selection (the training suite at seed 1000) >= 36/40.
# ASTRA=PATH runs a binary built beforehand instead of building one.
set -euo pipefail
cd "$(dirname "$0")/../.."
WORK=${WORK:-work/astra-round16}
NAME=${NAME:-r16}
CONFIG=${CONFIG:-policy/configs/astra-small-binned-fresh-all-copy.toml}
export WORK NAME CONFIG
FROM=d70eb17 DART=1200 DART_SEED=60 DAGGER=800 DAGGER_SEED=61 MISSES=400 \
  MISS_SEED=62 TALL_DART=0 TALL_DAGGER=0 BETA=0.2 EPOCHS=4 \
  VAL_MIN=297 SEL_MIN=36 RECIPE="bash policy/recipes/astra-small-round16.sh (round 16 of $WORK)" \
  exec bash policy/recipes/astra-small-next-round.sh
