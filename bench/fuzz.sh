#!/usr/bin/env bash
# Fuzzes every reader a user can point at a file (g2o, seq JSON, paper-layout JSON, SDF JSON,
# dataset manifest, model configs, safetensors, PNG) for MINUTES each, on stable Rust, with the
# seed corpus in crates/fuzz/corpus. Panicking or slow inputs are saved under fuzz-crashes/.
# Usage: bench/fuzz.sh [MINUTES] [READER|all] [SEED]      (default: 10 minutes, all, seed 1)
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cargo build --release --quiet --manifest-path "$root/Cargo.toml" -p touchtrack-fuzz
"$root/target/release/touchtrack-fuzz" run "${2:-all}" --minutes "${1:-10}" --seed "${3:-1}" \
  --corpus "$root/crates/fuzz/corpus" --crashes "$root/fuzz-crashes"
