#!/usr/bin/env bash
# Round 18 of policy/checkpoints/astra-small/: round 17's data plan with the expert's labels
# fixed for tall objects. Round 17 (the tall training suite beside the usual one) did not
# teach round 16z to lift a bottle it holds: the stateless labeller (`Expert::label`) counted
# a grasped object as in the hand only with the TCP within 4 cm of its centre, so a tall one
# grasped near its top, still resting on the table, was "something else grasped: let go" (the
# label opened the hand where the expert itself lifts; 749 such labels in 400 of round 17's
# tall DAgger episodes), and over the container a hand released from a tall object's top was
# too high for the retreat rule. Both fixed in scenarios/src/expert.rs (tested against the
# expert's own bottle episode, scenarios/tests/labels.rs).
# Round 16z (shipped, 803c6ea) acts; DART 600 (seed 73) and 600 on the tall suite (seed 74)
# beside DAgger (the expert's label executed in 20 % of the decisions): 600 (seed 75), 300
# forced misses (seed 76) and 600 on the tall suite (seed 77); round 16z continued for 4
# epochs on those 2700 only (earlier rounds' data carry the old labels).
# The rule, fixed before any number of this round: a candidate when validation (the
# evaluation suite at seed 11, 40 per split) >= round 16z's 295/320 and selection (the
# training suite at seed 1000) >= 36/40 (then exported to work/astra-round18/astra-small);
# it ships when on validation seed 12 (100 per split, scripts/validation-seed12.sh) it beats
# round 16z's 740/800 by >= 16. Never the evaluation seeds.
# About 1 h here (2 cores). Resumable and deterministic by its seeds
# (astra-small-next-round.sh). ASTRA=PATH runs a binary built beforehand.
#
#   bash policy/recipes/astra-small-round18.sh            # into work/astra-round18/
set -euo pipefail
cd "$(dirname "$0")/../.."
WORK=${WORK:-work/astra-round18}
export WORK
FROM=803c6ea NAME=r18 \
  DART=600 DART_SEED=73 TALL_DART=600 TALL_DART_SEED=74 DAGGER=600 DAGGER_SEED=75 \
  MISSES=300 MISS_SEED=76 TALL_DAGGER=600 TALL_DAGGER_SEED=77 BETA=0.2 EPOCHS=4 \
  CONFIG=policy/configs/astra-small-binned-fresh-all-copy-grasp-z.toml \
  VAL_MIN=295 SEL_MIN=36 RECIPE="bash policy/recipes/astra-small-round18.sh (round 18 of $WORK)" \
  exec bash policy/recipes/astra-small-next-round.sh
