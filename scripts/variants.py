"""Catalogue and suite variants for the diagnostic scripts (issue 13): one task at a time, from a
copy of scenarios/catalogue.toml that changes some fields of one object entry.

    python3 scripts/variants.py OUT SPEC.json [SPLIT]

SPEC: {"VARIANT": {"object": KIND, "color": COLOR, "container": [KIND, COLOR],
                   "change": {KIND: {FIELD: TOML_VALUE, ...}, ...}}, ...}
writes OUT/catalogue-VARIANT.toml and OUT/suite-VARIANT.toml (one split, one task, 2-4
distractors, the evaluation suite's decision and time limits) for each variant. SPLIT (default
`variant`) names the split and its group and starts the suite's name; an episode's seed is drawn
from the split's name, so one name gives every variant the same scenes' seeds.
"""
import json
import re
import sys


def changed(src, name, fields):
    """`src` with the fields of object `name` replaced (each must occur exactly once)."""
    blocks = src.split("[[object]]")
    hit = 0
    for i, b in enumerate(blocks):
        if re.search(r'^name = "%s"$' % re.escape(name), b, re.M):
            for k, v in fields.items():
                line = "%s = %s" % (k, v)
                b, n = re.subn(r"^%s = .*$" % re.escape(k), lambda _: line, b, flags=re.M)
                if n != 1:
                    sys.exit(f"variants.py: {name}.{k} occurs {n} times in the catalogue")
            blocks[i] = b
            hit += 1
    if hit != 1:
        sys.exit(f"variants.py: object {name} occurs {hit} times in the catalogue")
    return "[[object]]".join(blocks)


def suite(v, obj, color, container, split):
    kind, ccolor = container
    prep = "onto" if kind == "plate" else "into"
    return f'''[suite]
name = "{split}-{v}"
max_decision_steps = 20
time_limit_s = 60.0
catalogue = "catalogue-{v}.toml"

[[split]]
name = "{split}"
group = "{split}"
distractors = [2, 4]

[[task]]
name = "{color}_{obj}_{prep}_{ccolor}_{kind}"
group = "{split}"
target = {{ object = "{obj}", color = "{color}" }}
container = {{ object = "{kind}", color = "{ccolor}" }}
'''


def main():
    out, spec = sys.argv[1], json.load(open(sys.argv[2]))
    split = sys.argv[3] if len(sys.argv) > 3 else "variant"
    src = open("scenarios/catalogue.toml").read()
    for v, s in spec.items():
        catalogue = src
        for name, fields in s.get("change", {}).items():
            catalogue = changed(catalogue, name, fields)
        open(f"{out}/catalogue-{v}.toml", "w").write(catalogue)
        open(f"{out}/suite-{v}.toml", "w").write(suite(v, s["object"], s["color"], s["container"], split))


if __name__ == "__main__":
    main()
