#!/usr/bin/env bash
# Does the tracker's per-step cost grow with the stream's length? Simulates disc pushing
# streams of 450, 9000 and 100000 steps (seeded), tracks them in oracle mode (the tactile factor
# count of learnt mode without needing a model), with the default settings (a 500-step fixed
# lag) and with --full-smoothing, and prints the update time (median, p99, max) over the steps
# in contact — over the whole stream and over its first and last 450 steps — and the causal
# translation error (RMS) over the first and the last 450 steps. One thread, so the figures
# are the update's own.
# Usage: bench/tracker_scale.sh [STEPS...]   (default: 450 9000 100000; 100000 only by default)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(dirname "$here")"
steps=("$@"); [ ${#steps[@]} -gt 0 ] || steps=(450 9000 100000)
cargo build --release --quiet --manifest-path "$root/Cargo.toml" -p touchtrack
tt="$root/target/release/touchtrack"
out="$here/out/tracker_scale"; mkdir -p "$out"
export RAYON_NUM_THREADS=1
printf '%8s %-9s %8s %8s %8s | %9s %9s | %9s %9s | %9s %9s | %9s\n' steps smoothing "med ms" "p99 ms" "max ms" "first med" "first p99" "last med" "last p99" "causal 1st" "causal end" "rmse mm"
for n in "${steps[@]}"; do
  data="$out/disc_$n"
  [ -f "$data/manifest.json" ] || "$tt" simulate --shape disc --sequences 1 --steps "$n" --image-size 32x32 --seed 8 --quiet --force --out "$data"
  kinds=(default full); [ "$n" -le 20000 ] || kinds=(default)
  for label in "${kinds[@]}"; do
    extra=(); [ "$label" = default ] || extra=(--full-smoothing)
    "$tt" track --data "$data" --split all --mode oracle --force --out "$out/track_$n" "${extra[@]}" > /dev/null
    python3 - "$out/track_$n/disc/seq/seq_0000.json" "$n" "$label" <<'PYEOF'
import json, sys
d = json.load(open(sys.argv[1]))
steps = d["steps"]
def stats(rows):
    ms = sorted(r["update_ms"] for r in rows if r["contact_detected"])
    if not ms:
        return float("nan"), float("nan")
    q = lambda p: ms[min(len(ms) - 1, round(p * (len(ms) - 1)))]
    return q(0.5), q(0.99)
def causal_mm(rows):
    e = [(r["causal"][0] - r["truth"][0]) ** 2 + (r["causal"][1] - r["truth"][1]) ** 2 for r in rows]
    return 1e3 * (sum(e) / max(len(e), 1)) ** 0.5
a, b, c = stats(steps), stats(steps[:450]), stats(steps[-450:])
top = max((r["update_ms"] for r in steps if r["contact_detected"]), default=float("nan"))
print(f"{sys.argv[2]:>8} {sys.argv[3]:<9} {a[0]:>8.3f} {a[1]:>8.3f} {top:>8.1f} | {b[0]:>9.3f} {b[1]:>9.3f} | {c[0]:>9.3f} {c[1]:>9.3f} | {causal_mm(steps[:450]):>9.2f} {causal_mm(steps[-450:]):>9.2f} | {d['final']['trans_euclidean']*1e3:>9.2f}")
PYEOF
  done
done
