#!/usr/bin/env bash
# Moves one trained auto-encoder checkpoint to the PyTorch reference model and back, checking
# that both compute the same reconstruction to 1e-5.
# Usage: bench/autoencoder_weights_check.sh [paper|fast]
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(dirname "$here")"
preset="${1:-fast}"
venv="$here/.venv-torch"
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import torch, safetensors, PIL, numpy" 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet torch numpy pillow safetensors
fi
cargo build --release --quiet --manifest-path "$repo/Cargo.toml"
tt="$repo/target/release/touchtrack"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
"$tt" simulate --shape disc --sequences 3 --steps 300 --image-size 32x32 --seed 1 --quiet --out "$work/data"
"$tt" train features --data "$work/data" --preset "$preset" --epochs 1 --max-per-sequence 40 --out "$work/ae" --json > /dev/null
"$tt" train export-torch --model "$work/ae" --out "$work/torch.safetensors"
# Touchtrack → PyTorch: the same reconstruction of the check input.
(cd "$here" && "$venv/bin/python" autoencoder_weights_check.py "$work/torch.safetensors" "$work/ae/config.json" "$work/back.safetensors")
# PyTorch → touchtrack: the state dict PyTorch saved reads back into a model folder, and exports
# the same check output again.
"$tt" train import-torch --weights "$work/back.safetensors" --like "$work/ae" --out "$work/ae-back"
"$tt" train export-torch --model "$work/ae-back" --out "$work/torch2.safetensors"
(cd "$here" && "$venv/bin/python" autoencoder_weights_check.py "$work/torch2.safetensors" "$work/ae/config.json" "$work/back2.safetensors")
