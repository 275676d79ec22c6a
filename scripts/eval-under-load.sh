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
import json, sys
def strip(v):
    # What may differ: wall times, and the fields that say how a result was made.
    if isinstance(v, dict):
        return {k: strip(x) for k, x in v.items()
                if k not in ("wall_time_s", "shard", "merged_shards")}
    return v
a, b = (strip(json.load(open(f))) for f in sys.argv[1:3])
same = a == b
print("merged shards equal the whole run:", same)
if not same:
    for k in sorted(set(a) | set(b)):
        if a.get(k) != b.get(k):
            print("  differs:", k)
    sys.exit(1)
EOF
