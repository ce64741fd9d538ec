#!/usr/bin/env bash
# Builds the Python package (maturin, abi3 wheel) in its own virtual environment, installs it and
# runs its tests against the workspace's release binary. Called by .ci/run; needs PyPI.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(dirname "$here")"
venv="${TOUCHTRACK_VENV:-$repo/target/python-venv}"
python3 -m venv "$venv"
"$venv/bin/pip" install --quiet --disable-pip-version-check "maturin>=1.8,<2" "numpy>=1.21" "pytest>=7" "mcap>=1.1" "mcap-ros2-support>=0.5" "rosbags>=0.9"
# The workspace's target folder: the crates the bindings share are built once.
export CARGO_TARGET_DIR="$repo/target"
wheels="$(mktemp -d)"
trap 'rm -rf "$wheels"' EXIT
"$venv/bin/maturin" build --release --quiet -m "$here/Cargo.toml" --out "$wheels"
"$venv/bin/pip" install --quiet --force-reinstall --no-deps "$wheels"/touchtrack-*.whl
cargo build --release --quiet --bin touchtrack --manifest-path "$repo/Cargo.toml"
export TOUCHTRACK_BIN="$repo/target/release/touchtrack"
cd "$here"
# `pytest`, not `python -m pytest`: the working folder must not shadow the installed package.
"$venv/bin/pytest" -q tests "$@"
