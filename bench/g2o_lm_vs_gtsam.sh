#!/usr/bin/env bash
# Times GTSAM's Levenberg-Marquardt against `touchtrack solve --method lm` on the public g2o
# graphs, in the same run, and prints a table (time ratio, both final errors).
# Sets up its own Python venv with gtsam under bench/.venv.
# Usage: bench/g2o_lm_vs_gtsam.sh [DATA_DIR] [REPEATS]
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(dirname "$here")"
data="${1:-$root/../shared/data/g2o}"
repeats="${2:-3}"
source "$here/venv.sh"
cargo build --release --quiet --manifest-path "$root/Cargo.toml" -p touchtrack
tt="$root/target/release/touchtrack"
printf '%-16s %7s %7s %12s %12s %8s %16s %16s\n' file poses edges "gtsam s" "touchtrack s" ratio "gtsam error" "touchtrack error"
for f in intel CSAIL MIT manhattan city10000; do
  file="$data/$f.g2o"
  [ -f "$file" ] || { echo "skip $f (missing $file)"; continue; }
  "$PY" - "$file" "$tt" "$repeats" "$here/gtsam_lm.py" <<'PYEOF'
import json, subprocess, sys
file, tt, repeats, script = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
def best(cmd):
    runs = [json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout) for _ in range(repeats)]
    return min(runs, key=lambda r: r["solve_seconds"])
g = best([sys.executable, script, file])
t = best([tt, "solve", file, "--method", "lm", "--json"])
name = file.rsplit("/", 1)[-1]
print(f"{name:<16} {t['poses']:>7} {t['edges']:>7} {g['solve_seconds']:>12.4f} {t['solve_seconds']:>12.4f} "
      f"{t['solve_seconds']/g['solve_seconds']:>8.3f} {g['final_error']:>16.6f} {t['final_error']:>16.6f}")
PYEOF
done
echo "(best of $repeats runs each; time = optimiser only, file parsing excluded; error = 0.5*sum||r||^2_Sigma)"
