#!/usr/bin/env bash
# A from-scratch recipe sized for issue 13's budget (the whole recipe in <= 3 h on this 2-core
# machine): policy/recipes/astra-small.sh with its chain cut to two rounds and the shipped
# checkpoint's configuration from the start. The shipped checkpoint (round 10) came from about
# 7 h of rounds, each warm-started from the last (astra-small.sh's header); this asks what one
# sitting buys. Measured here (BENCHMARKS.md "The 3-hour recipe"): build 6 min, data 19 min,
# round 0 22 min, DAgger data 8 min, round 1 about 36 min, selection and validation 2-5 min:
# about 1 h 35 min; validation 121/320 (round 10: 289), and 260/320 with copy heads
# (CONFIG=policy/configs/astra-small-binned-fresh-all-copy.toml). Resumable and deterministic
# by its seeds: rerun it after an interruption and it continues (finished stages skipped, an
# interrupted training resumed).
#
#   bash policy/recipes/astra-small-3h.sh       # into work/astra-3h/, the checkpoint in work/astra-3h/export
#   CONFIG=policy/configs/astra-small-binned-fresh-all-copy.toml WORK=work/astra-3h-copy \
#     bash policy/recipes/astra-small-3h.sh     # the same with copy heads from the start
#
# 1. DART: 1200 expert episodes with 1 cm of grasp noise (seed 0) and 300 with the first grasp
#    forced beside the object (seed 2), every observation labelled by the expert.
# 2. Round 0: policy/configs/astra-small-binned-fresh-all.toml (the shipped round's: binned
#    positions, tied heads, smoothed targets, fresh words and whole fresh prompts), from a
#    seeded initialisation, 12 epochs.
# 3. DAgger: 800 episodes with round 0 acting (the expert's label executed in 20 % of the
#    decisions, seed 1) and 400 whose first grasp is forced beside the object (seed 3); round 1
#    warm-started from round 0 on all the data, 8 epochs; kept when better on the selection
#    seeds (the training suite at seed 1000, 40 episodes).
# 4. Export (f16) to OUT, and its validation: the evaluation suite at seed 11, 40 per split
#    (never the evaluation seeds), into $WORK/val11-export.json.
# ASTRA=PATH runs a binary built beforehand instead of building one.
set -euo pipefail
cd "$(dirname "$0")/../.."
WORK=${WORK:-work/astra-3h}
OUT=${OUT:-$WORK/export}
export WORK OUT
started=$(date +%s)
CONFIG=${CONFIG:-policy/configs/astra-small-binned-fresh-all.toml} DEMOS=1200 MISSES=300 EPOCHS=12 \
  DAGGER=800 DAGGER_MISSES=400 R1_EPOCHS=8 R2_EPOCHS=0 \
  bash policy/recipes/astra-small.sh
ASTRA=${ASTRA:-./target/release/astra}
if [ ! -f "$WORK/val11-export.json" ]; then
  echo "== $(date -u +%H:%M:%S) validation of $OUT (eval suite, seed 11, 40 per split)" >&2
  "$ASTRA" eval scenarios/suites/eval.toml --checkpoint "$OUT" --episodes 40 --seed 11 --json \
    > "$WORK/val11-export.json.tmp"
  mv "$WORK/val11-export.json.tmp" "$WORK/val11-export.json"
fi
python3 - "$WORK/val11-export.json" "$started" <<'PY'
import json, sys, time
r = json.load(open(sys.argv[1]))
o = r["overall"]
by = " ".join(f"{k} {s['successes']}" for k, s in r["splits"].items())
print(f"validation {o['successes']}/{o['episodes']} ({by}); this sitting {(time.time() - float(sys.argv[2])) / 60:.0f} min")
PY
