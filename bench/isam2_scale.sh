#!/usr/bin/env bash
# The iSAM2 replay-time curve on seeded synthetic chains with local loop closures
# (`touchtrack bench chain`: 20% of poses get a closure at most 50 poses back), 10k–200k poses,
# and GTSAM's replay on the smaller ones in the same run (same protocol as isam2_vs_gtsam.sh).
# Usage: bench/isam2_scale.sh [SIZES...] [--gtsam SIZES...]   (default: 10000 … 200000, GTSAM at 10000 20000)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(dirname "$here")"
sizes=(); gtsam_sizes=(10000 20000); mode=tt
for a in "$@"; do
  if [ "$a" = "--gtsam" ]; then mode=g; gtsam_sizes=(); continue; fi
  if [ $mode = tt ]; then sizes+=("$a"); else gtsam_sizes+=("$a"); fi
done
[ ${#sizes[@]} -gt 0 ] || sizes=(10000 20000 50000 100000 200000)
cargo build --release --quiet --manifest-path "$root/Cargo.toml" -p touchtrack
tt="$root/target/release/touchtrack"
out="$here/out/chains"; mkdir -p "$out"
printf '%8s %10s %10s %10s %10s %10s %12s\n' poses "total s" "steps s" "refine s" "med ms" "p99 ms" "final error"
for n in "${sizes[@]}"; do
  f="$out/chain_$n.g2o"
  [ -f "$f" ] || "$tt" bench chain --poses "$n" --out "$f" > /dev/null
  "$tt" solve "$f" --method isam2 --relin-threshold 0.01 --relin-skip 1 --refine 10 --json | python3 -c "
import json, sys
d = json.load(sys.stdin)
print(f\"{d['poses']:>8} {d['total_seconds']:>10.2f} {d['total_seconds'] - d['refine_seconds']:>10.2f} {d['refine_seconds']:>10.2f} {d['step_ms_median']:>10.4f} {d['step_ms_p99']:>10.3f} {d['final_error']:>12.3f}\")"
done
if [ ${#gtsam_sizes[@]} -gt 0 ]; then
  for n in "${gtsam_sizes[@]}"; do
    [ -f "$out/chain_$n.g2o" ] || "$tt" bench chain --poses "$n" --out "$out/chain_$n.g2o" > /dev/null
  done
  names=(); for n in "${gtsam_sizes[@]}"; do names+=("chain_$n"); done
  "$here/isam2_vs_gtsam.sh" "$out" "${names[@]}"
fi
