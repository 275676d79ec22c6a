#!/usr/bin/env python3
"""Grasp heights in DAgger datasets: the learner's z against the expert's label at every grasp
decision (the label closes the gripper while the hand is open and holds nothing).

    python3 scripts/grasp-z.py work/astra-round12/dagger-tall work/astra-round12/dagger ...

Prints (1) how the label's z bin relates to the bin of the target's `grasp_z` feature (the
target: the non-container object nearest the label's x/y), (2) for the decisions the learner
made, its z bin against the label's (one row per label bin), and (3) by the target's kind and
grasp height: the mean error (bins, against the feature's value) and the share more than 1.5
bins off. Each dataset is what `astra generate --policy astra --label expert` writes.
"""
import collections
import glob
import json
import os
import sys

# scenarios::action::ActionSpace::default(): x 0.2..0.8 (100 bins), y -0.5..0.5 (100), z 0..0.5 (50).
X0, DX, Y0, DY, DZ = 0.2, 0.006, -0.5, 0.01, 0.01


def decisions(root):
    words = open(os.path.join(root, "vocab.txt")).read().split("\n")
    for f in sorted(glob.glob(os.path.join(root, "episodes", "*.json"))):
        ep = json.load(open(f))
        for s in ep["steps"]:
            label = s.get("label")
            p = s["proprio"]
            # proprio: q1..q7, finger, gripper_width, grasped, tcp xyz, tcp quaternion
            if not label or label[6] != 0 or p[9] != 0 or p[8] <= 0.03:
                continue
            lx, ly = X0 + (label[0] + 0.5) * DX, Y0 + (label[1] + 0.5) * DY
            objects = [o for o in s["objects"] if o[3] == 0]
            if not objects:
                continue
            o = min(objects, key=lambda o: (o[4] - lx) ** 2 + (o[5] - ly) ** 2)
            kind = words[int(o[0])] if int(o[0]) < len(words) else str(o[0])
            yield s["action"], label, s.get("actor"), o[12], kind


def main(roots):
    if not roots:
        sys.exit(__doc__)
    rows = [d for r in roots for d in decisions(r)]
    same = collections.Counter(label[2] - int(gz / DZ) for _, label, _, gz, _ in rows)
    print(f"{len(rows)} grasp decisions; label z bin - bin(grasp_z): {sorted(same.items())}")
    print("\nthe learner's z bin by the label's (count of each):")
    by_label = collections.defaultdict(collections.Counter)
    for a, label, actor, _, _ in rows:
        if actor == "learner" and a:
            by_label[label[2]][a[2]] += 1
    for z in sorted(by_label):
        c = by_label[z]
        n = sum(c.values())
        print(f"  label {z:2d} ({n:3d}, exact {c[z] / n:4.0%}): {dict(sorted(c.items()))}")
    print("\nby target kind and grasp_z (bins of 1 cm, 3 at a time), learner's decisions within 6 bins:")
    by_kind = collections.defaultdict(list)
    for a, label, actor, gz, kind in rows:
        if actor == "learner" and a and abs(a[2] - label[2]) <= 6:
            by_kind[(kind, int(gz / DZ) // 3 * 3)].append(a[2] + 0.5 - gz / DZ)
    for (kind, z), errs in sorted(by_kind.items()):
        off = sum(abs(e) > 1.5 for e in errs) / len(errs)
        print(f"  {kind:<10} {z:2d}-{z + 2:2d}: n {len(errs):4d}, mean error {sum(errs) / len(errs):+.2f} bins, > 1.5 bins off {off:4.0%}")


if __name__ == "__main__":
    main(sys.argv[1:])
