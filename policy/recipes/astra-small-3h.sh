#!/usr/bin/env bash
# A from-scratch recipe sized for issue 13's budget (the whole recipe in <= 3 h on this 2-core
# machine): policy/recipes/astra-small.sh with its chain cut to two rounds and the shipped
# checkpoint's configuration from the start, then a second DAgger round
# (astra-small-next-round.sh). The shipped checkpoint came from about 7 h of rounds, each
# warm-started from the last (astra-small.sh's header), and round 16z on top; this asks what
# one sitting buys. Measured here (BENCHMARKS.md "The 3-hour recipe"): build 6 min, data 19
# min, round 0 22 min, DAgger data 8 min, round 1 about 36 min, selection and validation 2-5
# min: about 1 h 35 min to round 1; validation 121/320 (round 10: 289), and 260/320 with copy
# heads (CONFIG=policy/configs/astra-small-binned-fresh-all-copy.toml); the second round
# (stage 5) 43 min more with copy heads (data 13, training 28, evaluations 2.5, beside other
# work): 279/320, so about 2 h 20 min in all. Resumable and deterministic by its seeds: rerun
# it after an interruption and it continues (finished stages skipped, an interrupted
# training resumed).
#
#   bash policy/recipes/astra-small-3h.sh       # into work/astra-3h/, the checkpoint in work/astra-3h/final
#   CONFIG=policy/configs/astra-small-binned-fresh-all-copy.toml WORK=work/astra-3h-copy \
#     bash policy/recipes/astra-small-3h.sh     # the same with copy heads from the start
#   ROUND2=0 ...                                # stop after round 1 (stages 1-4)
#   ROUND3=1 ...                                # and a third DAgger round (stage 6)
#
# 1. DART: 1200 expert episodes with 1 cm of grasp noise (seed 0) and 300 with the first grasp
#    forced beside the object (seed 2), every observation labelled by the expert.
# 2. Round 0: CONFIG (default policy/configs/astra-small-binned-fresh-all.toml, the shipped
#    round 10's: binned positions, tied heads, smoothed targets, fresh words and whole fresh
#    prompts), from a seeded initialisation, 12 epochs.
# 3. DAgger: 800 episodes with round 0 acting (the expert's label executed in 20 % of the
#    decisions, seed 1) and 400 whose first grasp is forced beside the object (seed 3); round 1
#    warm-started from round 0 on all the data, 8 epochs; kept when better on the selection
#    seeds (the training suite at seed 1000, 40 episodes).
# 4. Export (f16) to OUT, and its validation: the evaluation suite at seed 11, 40 per split
#    (never the evaluation seeds), into $WORK/val11-export.json.
# 5. (ROUND2=1, the default) A second DAgger round with round 1's export acting: DART 1200
#    (seed 70) beside DAgger 800 (seed 71) and 400 forced misses (seed 72); round 1 continued
#    R2_EPOCHS (6) on those 2400 only; kept when its validation is at least round 1's + 8 and
#    its selection at least 36/40; the recipe's final checkpoint, $WORK/final, is then its
#    export, else a copy of round 1's.
# 6. (ROUND3=1; off by default) A third DAgger round with round 2's export acting, whether or not
#    round 2 was kept: DART 1200 (seed 81) beside DAgger 800 (seed 82) and 400 forced misses
#    (seed 83), in $WORK/round3; round 2 continued R2_EPOCHS on those only. The rule, fixed
#    before it first ran: it replaces the final checkpoint when its validation is at least
#    round 1's + 8 and at least a kept round 2's, and its selection at least 36/40. About 33
#    min more alone on the machine (2 h 40 min from a fresh clone in all).
# ASTRA=PATH runs a binary built beforehand instead of building one.
set -euo pipefail
cd "$(dirname "$0")/../.."
WORK=${WORK:-work/astra-3h}
OUT=${OUT:-$WORK/export}
ROUND2=${ROUND2:-1}
ROUND3=${ROUND3:-0}
if [ "$ROUND3" -gt 0 ] && [ "$ROUND2" -eq 0 ]; then
  echo "ROUND3=1 needs the second round (ROUND2=1): round 3 continues round 2" >&2
  exit 2
fi
R2_EPOCHS=${R2_EPOCHS:-6}
CONFIG=${CONFIG:-policy/configs/astra-small-binned-fresh-all.toml}
export WORK OUT
started=$(date +%s)
CONFIG=$CONFIG DEMOS=1200 MISSES=300 EPOCHS=12 \
  DAGGER=800 DAGGER_MISSES=400 R1_EPOCHS=8 R2_EPOCHS=0 \
  bash policy/recipes/astra-small.sh
ASTRA=${ASTRA:-./target/release/astra}
if [ ! -f "$WORK/val11-export.json" ]; then
  echo "== $(date -u +%H:%M:%S) validation of $OUT (eval suite, seed 11, 40 per split)" >&2
  "$ASTRA" eval scenarios/suites/eval.toml --checkpoint "$OUT" --episodes 40 --seed 11 --json \
    > "$WORK/val11-export.json.tmp"
  mv "$WORK/val11-export.json.tmp" "$WORK/val11-export.json"
fi
summary() { # FILE: a validation file's successes, by split
  python3 - "$1" "$started" <<'PY'
import json, sys, time
r = json.load(open(sys.argv[1]))
o = r["overall"]
by = " ".join(f"{k} {s['successes']}" for k, s in r["splits"].items())
print(f"validation {o['successes']}/{o['episodes']} ({by}); this sitting {(time.time() - float(sys.argv[2])) / 60:.0f} min")
PY
}
summary "$WORK/val11-export.json"
if [ "$ROUND2" -gt 0 ]; then
  # 5. A second DAgger round: round 1's export acts (astra-small-next-round.sh, the recipe of
  #    the shipped rounds 10 and 16): DART (1200, seed 70) beside DAgger (800, seed 71) and
  #    forced misses (400, seed 72); round 1 continued R2_EPOCHS on the new data only. The rule,
  #    fixed before it ran: kept when its validation is at least round 1's + 8 and its
  #    selection at least 36/40; FINAL is then its export, else round 1's.
  v1=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['overall']['successes'])" \
    "$WORK/val11-export.json")
  FROM=3h-round1 FROM_DIR=$OUT NAME=r2 DART=1200 DART_SEED=70 DAGGER=800 DAGGER_SEED=71 \
    MISSES=400 MISS_SEED=72 CONFIG=$CONFIG TALL_DART=0 TALL_DAGGER=0 BETA=0.2 EPOCHS=$R2_EPOCHS \
    VAL_MIN=$((v1 + 8)) SEL_MIN=36 OUT=$WORK/final ASTRA=$ASTRA \
    RECIPE="bash policy/recipes/astra-small-3h.sh (round 2 of $WORK)" \
    bash policy/recipes/astra-small-next-round.sh
  if [ "$ROUND3" -gt 0 ]; then
    # 6. A third round from round 2's export (kept or not), in its own folder. Round 2's
    # verdict is the one its run just wrote (WORK/final may hold round 1's copy).
    [ -f "$WORK/r2.verdict" ] || { echo "no $WORK/r2.verdict: round 2 did not finish" >&2; exit 1; }
    read -r r2_verdict v2 _ < "$WORK/r2.verdict"
    vmin=$((v1 + 8))
    if [ "$r2_verdict" = kept ]; then vmin=$v2; fi
    FROM=3h-round2 FROM_DIR=$WORK/export-r2 NAME=r3 WORK=$WORK/round3 DART=1200 DART_SEED=81 \
      DAGGER=800 DAGGER_SEED=82 MISSES=400 MISS_SEED=83 CONFIG=$CONFIG TALL_DART=0 TALL_DAGGER=0 \
      BETA=0.2 EPOCHS=$R2_EPOCHS VAL_MIN=$vmin SEL_MIN=36 OUT=$WORK/round3/final ASTRA=$ASTRA \
      RECIPE="ROUND3=1 bash policy/recipes/astra-small-3h.sh (round 3 of $WORK)" \
      bash policy/recipes/astra-small-next-round.sh
    read -r r3_verdict _ < "$WORK/round3/r3.verdict"
    if [ "$r3_verdict" = kept ]; then
      # Round 3 kept: it is the final checkpoint.
      mkdir -p "$WORK/final"
      for f in "$WORK/round3/final"/*; do
        cp "$f" "$WORK/final/$(basename "$f").tmp"
        mv "$WORK/final/$(basename "$f").tmp" "$WORK/final/$(basename "$f")"
      done
    fi
  fi
  if [ ! -f "$WORK/final/model.safetensors" ]; then
    # Round 2 not kept: round 1's export is the final checkpoint.
    mkdir -p "$WORK/final"
    for f in "$OUT"/*; do
      cp "$f" "$WORK/final/$(basename "$f").tmp"
      mv "$WORK/final/$(basename "$f").tmp" "$WORK/final/$(basename "$f")"
    done
  fi
  echo "final checkpoint: $WORK/final; this sitting $(( ($(date +%s) - started) / 60 )) min" >&2
fi
