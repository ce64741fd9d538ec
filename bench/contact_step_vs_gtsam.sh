#!/usr/bin/env bash
# The contact step against GTSAM, in one run: GTSAM's iSAM2 on the pushing-graph proxy
# (bench/gtsam_push_proxy.py, pip gtsam), then `touchtrack bench contact-step` — our iSAM2 on the
# same proxy graph and the tracker itself (a simulated disc push, oracle mode) — with where each
# contact update's time goes, the floor of its dense kernels, and the ratios to GTSAM's
# contact median. One thread each. Usage: bench/contact_step_vs_gtsam.sh [STEPS]  (default 450)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(dirname "$here")"
steps="${1:-450}"
source "$here/venv.sh"
cargo build --release --quiet --manifest-path "$root/Cargo.toml" -p touchtrack
export RAYON_NUM_THREADS=1 OMP_NUM_THREADS=1 TBB_NUM_THREADS=1
gtsam_line="$("$PY" "$here/gtsam_push_proxy.py" "$steps")"
echo "$gtsam_line"
json="$("$root/target/release/touchtrack" bench contact-step --steps "$steps" --json)"
"$root/target/release/touchtrack" bench contact-step --steps "$steps"
"$PY" - "$gtsam_line" "$json" <<'PYEOF'
import json, re, sys
gtsam = float(re.search(r"contact median ([0-9.]+) ms", sys.argv[1]).group(1))
for p in json.loads(sys.argv[2]):
    ours = p["contact_update_ms"][0]
    print(f"{p['graph']}: contact update median {ours:.3f} ms = GTSAM proxy / {gtsam / ours:.1f}; "
          f"p99 / median {p['contact_update_ms'][1] / ours:.1f}; floor {p['floor_ms']:.3f} ms "
          f"(GTSAM proxy / {gtsam / p['floor_ms']:.1f}); update / floor {p['over_floor']:.1f} "
          f"(/ the floor at a third frontal: {ours / p['floor_third_frontal_ms']:.1f})")
PYEOF
