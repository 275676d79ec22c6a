#!/usr/bin/env bash
# Round 12 of policy/checkpoints/astra-small/: tall objects common in the data. Round 10 (shipped
# in d70eb17) closes 4-15 cm too low on box-shaped objects at the tallest the training suite
# stretches them (shape-scale.toml's seen_tall: round 10 30/40 on validation seed 11, against
# 98.5 % on seen_2_4) and on the 17 cm bottle, whatever the word (scripts/tall-objects.sh:
# BENCHMARKS.md "Tall objects"); in train.toml such heights are the tail of a uniform draw.
# So half the new data come from scenarios/suites/train-tall.toml (the same tasks, box-shaped
# objects stretched 2-3 times), beside round 11's data (the same seeds and counts: round 11 did
# not ship, validation 274/320, but its data are round 10's states; where WORK already holds
# them they are not generated again, e.g. after
#   mkdir -p work/astra-round12 && cp -al work/astra-round11/{from,dart,dagger,dagger-miss} work/astra-round12/
# as the round that ran was started), so that round 11 against round 12 is the effect of the
# tall data.
# About 2 h here (2 cores): 50 min of data, 55 min of training, 6 min of validation, selection
# and the seen_tall diagnostic. Resumable and deterministic by its seeds
# (astra-small-next-round.sh).
#
#   bash policy/recipes/astra-small-round12.sh            # into work/astra-round12/
#
# DART 1200 (seed 30) on train.toml and 600 (seed 43) on train-tall.toml beside DAgger with
# round 10 acting, 800 (seed 31) on train.toml, 600 (seed 44) on train-tall.toml and 400 forced
# misses (seed 32) on train.toml; round 10 continued 5 epochs with
# policy/configs/astra-small-binned-fresh-all.toml on these data only (3600 trajectories).
# The rule, fixed before any number of this round: kept when validation (the evaluation suite
# at seed 11, 40 per split; never the evaluation seeds) >= round 10's 276 + 8 = 284/320 and
# selection (the training suite at seed 1000) >= 36/40.
# ASTRA=PATH runs a binary built beforehand instead of building one.
set -euo pipefail
cd "$(dirname "$0")/../.."
WORK=${WORK:-work/astra-round12}
export WORK
FROM=d70eb17 NAME=r12 DART=1200 DART_SEED=30 DAGGER=800 DAGGER_SEED=31 MISSES=400 \
  MISS_SEED=32 BETA=0.2 TALL_DART=600 TALL_DART_SEED=43 TALL_DAGGER=600 TALL_DAGGER_SEED=44 EPOCHS=5 \
  CONFIG=policy/configs/astra-small-binned-fresh-all.toml VAL_MIN=284 SEL_MIN=36 \
  RECIPE="bash policy/recipes/astra-small-round12.sh (round 12 of $WORK)" \
  exec bash policy/recipes/astra-small-next-round.sh
