#!/usr/bin/env bash
# Times one keypoint auto-encoder training epoch (paper preset: K=1, 64x64, blocks [2,2,2],
# width 24, batch 32, Adam) in touchtrack and in PyTorch CPU, same architecture, same images,
# same thread count, in one run, and prints the ratio.
# Usage: bench/autoencoder_vs_pytorch.sh [DATA_DIR] [IMAGES] [paper|fast]
# Without DATA_DIR a small dataset is simulated into bench/out/ae-data first.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(dirname "$here")"
data="${1:-}"
images="${2:-512}"
preset="${3:-paper}"
venv="$here/.venv-torch"
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import torch, PIL, numpy" 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet torch numpy pillow
fi
cargo build --release --quiet --manifest-path "$root/Cargo.toml" -p touchtrack
tt="$root/target/release/touchtrack"
if [ -z "$data" ]; then
  data="$here/out/ae-data"
  [ -f "$data/manifest.json" ] || "$tt" simulate --shape all --sequences 4 --seed 5 --out "$data" --quiet
fi
threads=$(nproc)
fast=""; [ "$preset" = "fast" ] && fast="--fast"
t=$(RAYON_NUM_THREADS=$threads "$tt" bench autoencoder --data "$data" --images "$images" $fast --json)
p=$("$venv/bin/python" "$here/autoencoder_torch.py" "$data" "$images" "$preset" "$threads")
python3 - "$t" "$p" <<'PYEOF'
import json, sys
t, p = json.loads(sys.argv[1]), json.loads(sys.argv[2])
print(f"{'':<28} {'images':>7} {'epoch s':>9} {'step s':>8}")
for r in (p, t):
    print(f"{r['framework']:<28} {r['images']:>7} {r['epoch_seconds']:>9.2f} {r['step_seconds']:>8.3f}")
print(f"touchtrack / pytorch epoch time: {t['epoch_seconds'] / p['epoch_seconds']:.2f}x  (preset {t['preset']}, {t['threads']} threads)")
PYEOF
