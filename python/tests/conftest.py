"""Shared fixtures: the `touchtrack` binary the bindings are compared with, and small data."""

import json
import os
import pathlib
import subprocess

import pytest

import touchtrack as tt

REPO = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def cli():
    """Runs the `touchtrack` binary (TOUCHTRACK_BIN, else the workspace's release build)."""
    binary = pathlib.Path(os.environ.get("TOUCHTRACK_BIN", REPO / "target" / "release" / "touchtrack"))
    if not binary.is_file():
        pytest.fail(f"{binary} not found: build it with `cargo build --release` or set TOUCHTRACK_BIN")

    def run(*args, json_out=False):
        out = subprocess.run([str(binary), *map(str, args)], capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
        return json.loads(out.stdout) if json_out else out.stdout

    return run


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory):
    """Three disc sequences of 300 frames, 16×16 images, simulated from Python."""
    out = tmp_path_factory.mktemp("data") / "sim"
    tt.simulate(out, shapes=["disc"], sequences=3, steps=300, image_size=(16, 16), seed=3)
    return out
