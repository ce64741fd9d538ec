#!/usr/bin/env bash
# Times GTSAM's ISAM2 against `touchtrack solve --method isam2` on the same g2o replay, with the
# same settings, in the same run, and prints both timings, the ratio and both final errors.
# Usage: bench/isam2_vs_gtsam.sh [DATA_DIR] [FILES...]   (default files: intel city10000 manhattan)
# Settings: relinearize threshold 0.01, skip 1; full estimate every step; 10 convergence updates
# at the end in both. city10000 takes several minutes in GTSAM.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(dirname "$here")"
data="${1:-$root/../shared/data/g2o}"
shift || true
files=("$@")
[ ${#files[@]} -gt 0 ] || files=(intel city10000 manhattan)
source "$here/venv.sh"
cargo build --release --quiet --manifest-path "$root/Cargo.toml" -p touchtrack
tt="$root/target/release/touchtrack"
printf '%-15s %10s %10s %7s | %9s %9s %9s | %9s %9s %9s | %13s %13s\n' file "gtsam s" "tt s" ratio "g med ms" "g p99" "g max" "tt med" "tt p99" "tt max" "gtsam error" "tt error"
for f in "${files[@]}"; do
  file="$data/$f.g2o"
  [ -f "$file" ] || { echo "skip $f (missing $file)"; continue; }
  g=$(cd "$here" && "$PY" gtsam_isam2.py "$file" 0.01 1 10)
  t=$("$tt" solve "$file" --method isam2 --relin-threshold 0.01 --relin-skip 1 --refine 10 --json)
  "$PY" - "$g" "$t" "$f" <<'PYEOF'
import json, sys
g, t, name = json.loads(sys.argv[1]), json.loads(sys.argv[2]), sys.argv[3]
ge = g["final_error"] if g["final_error"] is not None else float("nan")
print(f"{name:<15} {g['total_seconds']:>10.3f} {t['total_seconds']:>10.3f} {t['total_seconds']/g['total_seconds']:>7.3f} | "
      f"{g['step_ms_median']:>9.3f} {g['step_ms_p99']:>9.3f} {g['step_ms_max']:>9.3f} | "
      f"{t['step_ms_median']:>9.3f} {t['step_ms_p99']:>9.3f} {t['step_ms_max']:>9.3f} | {ge:>13.6f} {t['final_error']:>13.6f}")
if g.get("failed"):
    print(f"  GTSAM failed: {g['failed']}")
PYEOF
done
echo "(times: whole replay incl. a full estimate per step and the final convergence updates; step = update + estimate)"
