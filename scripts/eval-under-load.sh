#!/usr/bin/env bash
# Issue 18, part 4: a long evaluation of the learned policy under load. Runs
#   astra eval SUITE --episodes N --seed SEED --json            (whole, both cores)
#   astra eval ... --shard 0/2, then --shard 1/2                 (one after the other)
#   astra eval --merge shard0.json shard1.json --json
# sampling the resident memory (VmRSS) of each run every 2 s, and reports: peak RSS, the RSS
# after the first and the last tenth of the run (growth per episode), and whether the merged
# shards' JSON equals the whole run's (every field but wall times and the shard fields).
#
#   scripts/eval-under-load.sh [ASTRA] [OUT]     (defaults: target/release/astra, /tmp/eval-load)
#   EPISODES=250 SEED=77 SUITE=scenarios/suites/eval.toml   (250 per split x 8 splits = 2000)
set -euo pipefail
astra=${1:-target/release/astra}
out=${2:-/tmp/eval-load}
episodes=${EPISODES:-250}
seed=${SEED:-77}
suite=${SUITE:-scenarios/suites/eval.toml}
mkdir -p "$out"

# run NAME ARGS...: the eval with its RSS sampled into $out/NAME.rss (seconds, kB)
run() {
  local name=$1
  shift
  "$astra" eval "$suite" --episodes "$episodes" --seed "$seed" --json "$@" > "$out/$name.json" &
  local pid=$! t0=$SECONDS
  : > "$out/$name.rss"
  while kill -0 "$pid" 2> /dev/null; do
    awk -v t=$((SECONDS - t0)) '/^VmRSS/ {print t, $2}' "/proc/$pid/status" >> "$out/$name.rss" 2> /dev/null || true
    sleep 2
  done
  wait "$pid"
  python3 - "$out/$name.rss" "$name" <<'EOF'
import sys
rows = [tuple(map(int, l.split())) for l in open(sys.argv[1]) if l.strip()]
kb = [k for _, k in rows]
n = max(1, len(kb) // 10)
print(f"{sys.argv[2]}: {rows[-1][0]} s, {len(kb)} samples, peak {max(kb) / 1024:.1f} MiB, "
      f"first tenth {sorted(kb[:n])[n // 2] / 1024:.1f} MiB, last tenth {sorted(kb[-n:])[n // 2] / 1024:.1f} MiB")
EOF
}

run whole
run shard0 --shard 0/2
run shard1 --shard 1/2
"$astra" eval --merge "$out/shard0.json" "$out/shard1.json" --json > "$out/merged.json"
python3 - "$out/whole.json" "$out/merged.json" <<'EOF'
import json, math, sys
SKIP = ("wall_time_s", "shard", "merged_shards")  # how a result was made, not what it says
def diffs(a, b, path=""):
    # Counts and names exactly; sums of floats (error sums, simulated time) to 1e-9 relative:
    # the shards add the same episodes' terms in another order.
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k not in SKIP:
                out += diffs(a.get(k), b.get(k), f"{path}.{k}")
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in diffs(x, y, f"{path}[{i}]")]
    if isinstance(a, float) and isinstance(b, float):
        return [] if math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12) else [f"{path}: {a} vs {b}"]
    return [] if a == b else [f"{path}: {a} vs {b}"]
a, b = (json.load(open(f)) for f in sys.argv[1:3])
d = diffs(a, b)
print("merged shards equal the whole run (floats to 1e-9):", not d)
for line in d[:20]:
    print("  differs:", line)
sys.exit(1 if d else 0)
EOF
