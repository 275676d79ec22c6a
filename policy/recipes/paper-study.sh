#!/usr/bin/env bash
# The paper's tables on this suite (issue 14): the five rows of its ablation trained on the same
# data for the same number of optimizer steps from the same seed, each evaluated on the
# evaluation suite, and the tables generated from the results (`astra report`).
#
#   bash policy/recipes/paper-study.sh                  # everything, into work/paper-study
#   SHARD=0/2 bash policy/recipes/paper-study.sh        # rows 0, 2, 4 (another machine: 1/2)
#   ROWS="astra-cdl astra" bash policy/recipes/paper-study.sh
#   TRAIN_SEEDS="0 1 2" ROWS="astra-cdl astra" ...     # the top two rows over three training seeds
#
# Rows (policy/configs/paper/ROW.toml: the shipped checkpoint's configuration,
# policy/configs/astra-small-mentions.toml, with copy heads and word mentions under every
# decoding; they differ only in the switches the paper ablates, and as in the paper only the
# first has CDL, its rows 2-5 being "Astra" without it):
#   astra-cdl      trajectory attention, action queries, CDL (alpha 0.1): the 3-hour recipe's
#                  round 0 (policy/recipes/astra-small-3h.sh), the same data, epochs and seed
#   astra          the same, alpha 0
#   no-trajectory  causal attention, action queries, alpha 0
#   no-queries     trajectory attention, autoregressive decoding, alpha 0
#   gato           causal attention, autoregressive decoding, alpha 0 (the Gato-like baseline)
# 1. Data, shared by every row: the 3-hour recipe's stage 1 (policy/recipes/astra-small-3h.sh):
#    1200 DART episodes (expert, 1 cm grasp noise, seed 0) and 300 with a forced first miss
#    (seed 2) of scenarios/suites/train.toml, every observation labelled by the expert.
#    DATA_FROM=DIR copies DIR/dart0 and DIR/miss0 instead when they are there (the same seeds:
#    e.g. work/astra-3h-labels), checked by `generate --resume` against what it would write.
# 2. Each row: `astra train` EPOCHS (12) from the seeded initialisation (each of TRAIN_SEEDS,
#    default 0), batch 16: the same optimizer steps for every row; the f16 export of its best
#    checkpoint (lowest validation loss on the datasets' held-out episodes) in
#    policy/checkpoints/paper/ROW (ROW-sS for another training seed).
# 3. Each row's evaluation: scenarios/suites/eval.toml, EPISODES (200) per split at seed EVAL_SEED
#    (1: the evaluation seeds, never used to train, tune or pick anything here), with a journal
#    (a killed evaluation resumes), into scenarios/results/paper/ROW.json.
# 4. Speed at the 19M size (SPEED=1, the default): paper/astra-cdl-19m.toml and
#    paper/no-queries-19m.toml trained one epoch on 40 of the episodes (only to have weights),
#    evaluated on SPEED_EPISODES (10) per split for their decision times, one thread (one
#    episode at a time, the engine on one core: a latency no other episode queues into), into
#    scenarios/results/paper-speed/ROW.json. The rows' own decision times (stage 3) come from
#    episodes run in parallel on every core: comparable between rows run on one machine under
#    the same load, not with these.
# 5. The tables: astra report scenarios/results/paper (and paper-speed) into
#    scenarios/results/paper/TABLES.md.
# Every stage is resumable and deterministic by its seeds: finished stages are skipped, an
# interrupted training resumes from its last epoch, an interrupted evaluation from its journal.
# ASTRA=PATH runs a binary built beforehand (default: cargo build --release).
set -euo pipefail
cd "$(dirname "$0")/../.."
WORK=${WORK:-work/paper-study}
ROWS=${ROWS:-"astra-cdl astra no-trajectory no-queries gato"}
TRAIN_SEEDS=${TRAIN_SEEDS:-0}
EPOCHS=${EPOCHS:-12}
EPISODES=${EPISODES:-200}
EVAL_SEED=${EVAL_SEED:-1}
SPEED=${SPEED:-1}
SPEED_EPISODES=${SPEED_EPISODES:-10}
SHARD=${SHARD:-0/1}
RESULTS=${RESULTS:-scenarios/results/paper}
CHECKPOINTS=${CHECKPOINTS:-policy/checkpoints/paper}
SUITE=scenarios/suites/train.toml
shard_i=${SHARD%/*}
shard_n=${SHARD#*/}
case "$shard_i/$shard_n" in
  *[!0-9/]* | /* | */) echo "SHARD=$SHARD: not I/N" >&2; exit 2 ;;
esac
[ "$shard_n" -ge 1 ] && [ "$shard_i" -lt "$shard_n" ] || { echo "SHARD=$SHARD: need I < N" >&2; exit 2; }
for r in $ROWS; do
  [ -f "policy/configs/paper/$r.toml" ] || { echo "ROWS: no policy/configs/paper/$r.toml" >&2; exit 2; }
done
if [ -z "${ASTRA:-}" ]; then
  cargo build --release
  ASTRA=./target/release/astra
fi
mkdir -p "$WORK" "$RESULTS" "$CHECKPOINTS"
stage() { echo "== $(date -u +%H:%M:%S) $*" | tee -a "$WORK/study.log" >&2; }
started=$(date +%s)
train() { # RUN CONFIG EPOCHS SEED DATA...: astra train into RUN (resumed from RUN/last), its
  # report in RUN.json
  local run=$1 config=$2 epochs=$3 seed=$4 d
  shift 4
  [ -f "$run.json" ] && return 0
  local args=(--config "$config" --out "$run" --epochs "$epochs" --seed "$seed")
  for d in "$@"; do args+=(--data "$d"); done
  [ -f "$run/last/state.json" ] && args+=(--resume)
  "$ASTRA" train "${args[@]}" --json > "$run.json.tmp"
  mv "$run.json.tmp" "$run.json"
}
evaluate() { # OUT.json CHECKPOINT EPISODES [THREADS]: the evaluation suite at EVAL_SEED, with a
  # journal; THREADS (default: all cores) for rayon
  [ -f "$1" ] && return 0
  RAYON_NUM_THREADS=${4:-${RAYON_NUM_THREADS:-}} "$ASTRA" eval scenarios/suites/eval.toml --checkpoint "$2" --episodes "$3" --seed "$EVAL_SEED" \
    --journal "$WORK/$(basename "$1" .json).journal" --json > "$1.tmp"
  mv "$1.tmp" "$1"
}

# 1. The shared data.
data() { # NAME SEED ARGS...: WORK/NAME, copied from DATA_FROM when it holds the same dataset
  local name=$1 seed=$2
  shift 2
  if [ -n "${DATA_FROM:-}" ] && [ -f "$DATA_FROM/$name/dataset.json" ] && [ ! -e "$WORK/$name" ]; then
    # A copy (the other recipe's folder stays its own); `generate --resume` then refuses it
    # unless this command would have written it, and completes it if it is not whole.
    cp -r "$DATA_FROM/$name" "$WORK/$name.tmp"
    mv "$WORK/$name.tmp" "$WORK/$name"
  fi
  "$ASTRA" generate --suite "$SUITE" --out "$WORK/$name" --seed "$seed" --label expert \
    --grasp-noise 0.01 "$@" --resume
}
stage "1. data: DART 1200 (seed 0) and 300 forced misses (seed 2)"
data dart0 0 --episodes 1200
data miss0 2 --episodes 300 --miss-first 1

# 2-3. The rows of this shard.
k=0
for seed in $TRAIN_SEEDS; do
  for row in $ROWS; do
    mine=$((k % shard_n == shard_i))
    k=$((k + 1))
    [ "$mine" = 1 ] || continue
    name=$row
    [ "$seed" = 0 ] || name=$row-s$seed
    run=$WORK/$name
    ckpt=$CHECKPOINTS/$name
    # A row whose export is already there (committed by an earlier run: work/ does not
    # outlive a machine) is not trained again: training is deterministic by its seed.
    if [ -f "$ckpt/model.safetensors" ] && [ -f "$ckpt/config.json" ] && [ -f "$ckpt/vocab.txt" ]; then
      stage "2. $name: exported before ($ckpt), not trained again"
    else
      stage "2. $name: policy/configs/paper/$row.toml, $EPOCHS epochs, training seed $seed"
      train "$run" "policy/configs/paper/$row.toml" "$EPOCHS" "$seed" "$WORK/dart0" "$WORK/miss0"
      "$ASTRA" policy export --checkpoint "$run/best" --out "$ckpt" --f16 --name "paper-$name" \
        --recipe "ROWS=$row TRAIN_SEEDS=$seed bash policy/recipes/paper-study.sh"
    fi
    stage "3. $name: evaluation suite, $EPISODES per split, seed $EVAL_SEED"
    evaluate "$RESULTS/$name.json" "$ckpt" "$EPISODES"
  done
done

# 4. Speed at the 19M size (shard 0 only).
if [ "$SPEED" = 1 ] && [ "$shard_i" = 0 ]; then
  mkdir -p "$RESULTS-speed"
  if [ ! -f "$WORK/speed-data/dataset.json" ]; then
    "$ASTRA" generate --suite "$SUITE" --out "$WORK/speed-data" --seed 0 --label expert \
      --grasp-noise 0.01 --episodes 40 --resume
  fi
  for row in astra-cdl-19m no-queries-19m; do
    stage "4. $row: one epoch on 40 episodes (weights to time), $SPEED_EPISODES per split"
    train "$WORK/$row" "policy/configs/paper/$row.toml" 1 0 "$WORK/speed-data"
    evaluate "$RESULTS-speed/$row.json" "$WORK/$row/best" "$SPEED_EPISODES" 1
  done
fi

# 5. The tables, from whatever results are there.
if ls "$RESULTS"/*.json > /dev/null 2>&1; then
  {
    echo "<!-- generated by policy/recipes/paper-study.sh: astra report $RESULTS -->"
    "$ASTRA" report "$RESULTS" --png "$RESULTS/by-split.png"
    if ls "$RESULTS-speed"/*.json > /dev/null 2>&1; then
      echo
      echo "At the 19M size (one epoch of training, success meaningless: only its speed table;"
      echo "astra report $RESULTS-speed):"
      echo
      "$ASTRA" report "$RESULTS-speed" | sed -n '/^Speed:/,$p'
    fi
  } > "$RESULTS/TABLES.md.tmp"
  mv "$RESULTS/TABLES.md.tmp" "$RESULTS/TABLES.md"
  stage "5. tables: $RESULTS/TABLES.md, $RESULTS/by-split.png; this sitting $(( ($(date +%s) - started) / 60 )) min"
fi
