#!/usr/bin/env bash
# Issue 13: why the learned policy takes the wrong object for the gray spatula (unseen_shape's
# `gray_spatula_onto_white_plate`: 6 of its 8 validation failures are grasps of strawberries,
# bananas, lemons and cubes, none of them gray). One task at a time onto the white plate, from
# copies of scenarios/catalogue.toml that change one entry (the evaluation's distractors,
# validation seed 11, never the evaluation seeds):
#   A  the gray spatula as it is (22 x 4 x 1 cm)          kind word never trained, gray known
#   B  the gray knife as it is (20 x 2 x 1.2 cm)           a word and shape the policy knows
#   C  the gray knife with the spatula's size              a known word on the spatula's shape
#   D  the gray spatula with the knife's size              the unknown word on a known shape
#   E  the red spatula                                     the unknown word, the commonest colour
#   F  the gray lemon with the spatula's shape             another unknown word (lemon: 10/10 of
#   G  the gray can with the spatula's shape                  its validation episodes), can and
#   H  the gray bottle with the spatula's shape               bottle the other unseen shapes' words
#   J  the gray spatula with the lemon's shape             the spatula's word on an easy shape
# F-H give that kind the one colour gray, so no distractor carries the target's word on another
# bar (the draws of the distractors differ from A's for it: the same seeds, other scenes). The
# summary reuses a variant's OUT/V.json when it is there: give another OUT for another checkpoint.
# Each writes OUT/V.json (astra eval --json) and OUT/V-failures.jsonl; the summary prints the
# successes, the failure causes and the objects the failed episodes' first grasps closed nearest.
#
#   scripts/spatula.sh [ASTRA] [OUT]       (defaults: target/release/astra, /tmp/spatula)
#   EPISODES=30 SEED=11 CHECKPOINT=DIR     (default: the built-in checkpoint)
set -euo pipefail
cd "$(dirname "$0")/.."
astra=${1:-target/release/astra}
out=${2:-/tmp/spatula}
episodes=${EPISODES:-30}
seed=${SEED:-11}
ckpt=()
[ -n "${CHECKPOINT:-}" ] && ckpt=(--checkpoint "$CHECKPOINT")
mkdir -p "$out"
variants="A-spatula B-knife C-knife-as-spatula D-spatula-as-knife E-red-spatula F-lemon-as-spatula
  G-can-as-spatula H-bottle-as-spatula J-spatula-as-lemon"

cat > "$out/spec.json" <<'JSON'
{
  "A-spatula": {"object": "spatula", "color": "gray", "container": ["plate", "white"]},
  "B-knife": {"object": "knife", "color": "gray", "container": ["plate", "white"]},
  "C-knife-as-spatula": {"object": "knife", "color": "gray", "container": ["plate", "white"],
    "change": {"knife": {"size": "[0.22, 0.04, 0.01]", "mass": "0.05"}}},
  "D-spatula-as-knife": {"object": "spatula", "color": "gray", "container": ["plate", "white"],
    "change": {"spatula": {"size": "[0.2, 0.02, 0.012]", "mass": "0.06"}}},
  "E-red-spatula": {"object": "spatula", "color": "red", "container": ["plate", "white"]},
  "F-lemon-as-spatula": {"object": "lemon", "color": "gray", "container": ["plate", "white"],
    "change": {"lemon": {"shape": "\"box\"", "size": "[0.22, 0.04, 0.01]", "mass": "0.05", "friction": "0.9", "grasp": "\"short_axis\"", "colors": "[\"gray\"]"}}},
  "G-can-as-spatula": {"object": "can", "color": "gray", "container": ["plate", "white"],
    "change": {"can": {"shape": "\"box\"", "size": "[0.22, 0.04, 0.01]", "mass": "0.05", "friction": "0.9", "grasp": "\"short_axis\"", "colors": "[\"gray\"]"}}},
  "H-bottle-as-spatula": {"object": "bottle", "color": "gray", "container": ["plate", "white"],
    "change": {"bottle": {"shape": "\"box\"", "size": "[0.22, 0.04, 0.01]", "mass": "0.05", "friction": "0.9", "grasp": "\"short_axis\"", "colors": "[\"gray\"]"}}},
  "J-spatula-as-lemon": {"object": "spatula", "color": "gray", "container": ["plate", "white"],
    "change": {"spatula": {"shape": "\"capsule\"", "size": "[0.025, 0.025]", "mass": "0.1", "friction": "0.8"}}}
}
JSON
python3 scripts/variants.py "$out" "$out/spec.json" spatula

for v in $variants; do
  [ -f "$out/$v.json" ] && continue
  "$astra" eval "$out/suite-$v.toml" "${ckpt[@]}" --episodes "$episodes" --seed "$seed" \
    --json --failures "$out/$v-failures.jsonl" > "$out/$v.json.tmp"
  mv "$out/$v.json.tmp" "$out/$v.json"
done

python3 - "$out" $variants <<'EOF'
import collections, json, re, sys
out = sys.argv[1]
for v in sys.argv[2:]:
    r = json.load(open(f"{out}/{v}.json"))["overall"]
    causes, first = collections.Counter(), collections.Counter()
    for line in open(f"{out}/{v}-failures.jsonl"):
        f = json.loads(line)
        causes[f["cause"]] += 1
        if f["grasped_near"]:
            # a distractor's scene name starts with its index: `distractor2_red_strawberry`
            first[re.sub(r"^distractor\d+_", "", f["grasped_near"][0]["object"])] += 1
    print(f"{v:20} {r['successes']:3}/{r['episodes']}  {dict(causes)}  first grasps {dict(first)}")
EOF
