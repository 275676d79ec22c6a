#!/usr/bin/env bash
# Issue 13: why the learned policy fails the tall unseen shapes (the 17 cm bottle). One task at
# a time, the bottle or the cube at 17 cm on a 5.6 cm footprint, four ways, each from a copy of
# scenarios/catalogue.toml that changes one entry (the evaluation's distractors, validation
# seed 11, never the evaluation seeds):
#   A  the bottle as it is (a cylinder, grasped at any yaw)      the word never trained
#   B  the bottle as a 5.6 x 5.6 x 17 cm box (short-axis grasp)   the word never trained
#   C  the cube as the bottle's cylinder                          a word the policy knows
#   D  the cube as a 5.6 x 5.6 x 17 cm box                        a word and a shape it knows
# Each writes OUT/V.json (astra eval --json) and OUT/V-failures.jsonl; the summary prints the
# successes, the failure causes and the heights of the first grasps that closed within 2 cm of
# the target's axis, against the clean grasp (cm; negative: lower).
#
#   scripts/tall-objects.sh [ASTRA] [OUT]    (defaults: target/release/astra, /tmp/tall-objects)
#   EPISODES=30 SEED=11 CHECKPOINT=DIR       (default: the built-in checkpoint)
set -euo pipefail
cd "$(dirname "$0")/.."
astra=${1:-target/release/astra}
out=${2:-/tmp/tall-objects}
episodes=${EPISODES:-30}
seed=${SEED:-11}
ckpt=()
[ -n "${CHECKPOINT:-}" ] && ckpt=(--checkpoint "$CHECKPOINT")
mkdir -p "$out"

cat > "$out/spec.json" <<'JSON'
{
  "A-bottle": {"object": "bottle", "color": "blue", "container": ["bin", "blue"]},
  "B-bottle-box": {"object": "bottle", "color": "blue", "container": ["bin", "blue"],
    "change": {"bottle": {"shape": "\"box\"", "size": "[0.056, 0.056, 0.17]", "grasp": "\"short_axis\""}}},
  "C-cube-cylinder": {"object": "cube", "color": "red", "container": ["bin", "blue"],
    "change": {"cube": {"shape": "\"cylinder\"", "size": "[0.028, 0.17]", "grasp": "\"any\""}}},
  "D-cube-box": {"object": "cube", "color": "red", "container": ["bin", "blue"],
    "change": {"cube": {"shape": "\"box\"", "size": "[0.056, 0.056, 0.17]", "grasp": "\"short_axis\""}}}
}
JSON
python3 scripts/variants.py "$out" "$out/spec.json" tall

for v in A-bottle B-bottle-box C-cube-cylinder D-cube-box; do
  [ -f "$out/$v.json" ] && continue
  "$astra" eval "$out/suite-$v.toml" "${ckpt[@]}" --episodes "$episodes" --seed "$seed" \
    --json --failures "$out/$v-failures.jsonl" > "$out/$v.json.tmp"
  mv "$out/$v.json.tmp" "$out/$v.json"
done

python3 - "$out" <<'EOF'
import collections, json, sys
out = sys.argv[1]
for v in ["A-bottle", "B-bottle-box", "C-cube-cylinder", "D-cube-box"]:
    r = json.load(open(f"{out}/{v}.json"))["overall"]
    causes, heights = collections.Counter(), []
    for line in open(f"{out}/{v}-failures.jsonl"):
        f = json.loads(line)
        causes[f["cause"]] += 1
        g = f.get("first_grasp")
        if g and g["lateral_m"] < 0.02:
            heights.append(round(100 * g["height_m"], 1))
    print(f"{v:16} {r['successes']:3}/{r['episodes']}  {dict(causes)}  heights {sorted(heights)}")
EOF
