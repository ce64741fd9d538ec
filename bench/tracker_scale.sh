#!/usr/bin/env bash
# Does the tracker's per-step cost grow with the stream's length? Simulates disc pushing
# streams of 450, 9000 and 100000 steps (seeded), tracks them in oracle mode (the tactile factor
# count of learnt mode without needing a model), full smoothing and --fixed-lag 300, and prints
# the update time (median, p99) over the steps in contact: over the whole stream and over its
# first and last 450 steps. One thread, so the figures are the update's own.
# Usage: bench/tracker_scale.sh [STEPS...]   (default: 450 9000 100000; 100000 only with fixed lag)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(dirname "$here")"
steps=("$@"); [ ${#steps[@]} -gt 0 ] || steps=(450 9000 100000)
cargo build --release --quiet --manifest-path "$root/Cargo.toml" -p touchtrack
tt="$root/target/release/touchtrack"
out="$here/out/tracker_scale"; mkdir -p "$out"
export RAYON_NUM_THREADS=1
printf '%8s %-12s %10s %10s | %10s %10s | %10s %10s | %9s\n' steps mode "med ms" "p99 ms" "first med" "first p99" "last med" "last p99" "rmse mm"
for n in "${steps[@]}"; do
  data="$out/disc_$n"
  [ -f "$data/manifest.json" ] || "$tt" simulate --shape disc --sequences 1 --steps "$n" --image-size 32x32 --seed 8 --quiet --force --out "$data"
  lags=("" "300"); [ "$n" -le 20000 ] || lags=("300")
  for lag in "${lags[@]}"; do
    extra=(); label=full; [ -z "$lag" ] || { extra=(--fixed-lag "$lag"); label="lag $lag"; }
    "$tt" track --data "$data" --split all --mode oracle --force --out "$out/track_$n" "${extra[@]}" > /dev/null
    python3 - "$out/track_$n/disc/seq_0000.json" "$n" "$label" <<'PYEOF'
import json, sys
d = json.load(open(sys.argv[1]))
steps = d["steps"]
def stats(rows):
    ms = sorted(r["update_ms"] for r in rows if r["contact_detected"])
    if not ms:
        return float("nan"), float("nan")
    q = lambda p: ms[min(len(ms) - 1, round(p * (len(ms) - 1)))]
    return q(0.5), q(0.99)
a, b, c = stats(steps), stats(steps[:450]), stats(steps[-450:])
print(f"{sys.argv[2]:>8} {sys.argv[3]:<12} {a[0]:>10.3f} {a[1]:>10.3f} | {b[0]:>10.3f} {b[1]:>10.3f} | {c[0]:>10.3f} {c[1]:>10.3f} | {d['final']['trans_euclidean']*1e3:>9.2f}")
PYEOF
  done
done
