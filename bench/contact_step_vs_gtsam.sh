#!/usr/bin/env bash
# The contact step against GTSAM, in one run: GTSAM's iSAM2 on the pushing-graph proxy
# (bench/gtsam_push_proxy.py, pip gtsam), then `touchtrack bench contact-step` — our iSAM2 on the
# same proxy graph and the tracker itself (a simulated disc push, oracle mode) — with where each
# contact update's time goes, the floor of its dense kernels, and the ratios to GTSAM's
# contact median. One thread each. The pair runs REPEATS times (default 3), alternating, so
# that a slow spell of the machine falls on both; the ratios printed last are of the medians
# over the repeats, with each repeat's own ratio beside them.
# Usage: bench/contact_step_vs_gtsam.sh [STEPS] [REPEATS]  (defaults 450, 3)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(dirname "$here")"
steps="${1:-450}"
repeats="${2:-3}"
source "$here/venv.sh"
cargo build --release --quiet --manifest-path "$root/Cargo.toml" -p touchtrack
export RAYON_NUM_THREADS=1 OMP_NUM_THREADS=1 TBB_NUM_THREADS=1
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
for r in $(seq 1 "$repeats"); do
  "$PY" "$here/gtsam_push_proxy.py" "$steps" > "$work/gtsam_$r.txt"
  cat "$work/gtsam_$r.txt"
  "$root/target/release/touchtrack" bench contact-step --steps "$steps" --json > "$work/ours_$r.json"
done
"$root/target/release/touchtrack" bench contact-step --steps "$steps"
"$PY" - "$work" "$repeats" <<'PYEOF'
import json, re, statistics, sys
work, repeats = sys.argv[1], int(sys.argv[2])
gtsam = [float(re.search(r"contact median ([0-9.]+) ms", open(f"{work}/gtsam_{r}.txt").read()).group(1))
         for r in range(1, repeats + 1)]
ours = [json.load(open(f"{work}/ours_{r}.json")) for r in range(1, repeats + 1)]
g = statistics.median(gtsam)
print(f"GTSAM proxy contact median over {repeats} repeats: {g:.3f} ms "
      f"({', '.join(f'{x:.2f}' for x in gtsam)})")
for i, p in enumerate(ours[0]):
    runs = [o[i] for o in ours]
    med = statistics.median(x["contact_update_ms"][0] for x in runs)
    p99 = statistics.median(x["contact_update_ms"][1] / x["contact_update_ms"][0] for x in runs)
    floor = statistics.median(x["floor_ms"] for x in runs)
    over = statistics.median(x["over_floor"] for x in runs)
    third = statistics.median(x["contact_update_ms"][0] / x["floor_third_frontal_ms"] for x in runs)
    each = ", ".join(f"{gt / x['contact_update_ms'][0]:.1f}" for gt, x in zip(gtsam, runs))
    print(f"{p['graph']}: contact update median {med:.3f} ms = GTSAM proxy / {g / med:.1f} "
          f"(each repeat: {each}); p99 / median {p99:.1f}; floor {floor:.3f} ms "
          f"(GTSAM proxy / {g / floor:.1f}); update / floor {over:.1f} "
          f"(/ the floor at a third frontal: {third:.1f})")
PYEOF
