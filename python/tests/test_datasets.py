"""Datasets and pushing logs into numpy; simulation from Python."""

import numpy as np
import pytest

import touchtrack as tt


def files(root):
    return {p.relative_to(root): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_read_dataset_gives_arrays(small_dataset):
    recs = tt.read_dataset(small_dataset)
    rec = recs[0]
    n = len(rec["times"])
    assert rec["object"].shape == (n, 3) and rec["sensor_measured"].shape == (n, 3)
    assert rec["contact"].dtype == np.bool_ and rec["contact"].any()
    assert rec["shape"] == {"shape": "disc", "radius_m": 0.088}
    assert len(rec["images"]) == n and rec["split"] in ("train", "validation", "test")
    paper = tt.read_dataset(small_dataset / "disc", layout="paper")
    assert paper and all(r["layout"] == "paper" for r in paper)


def test_simulate_is_deterministic_and_refuses_to_overwrite(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        tt.simulate(out, shapes=["rect"], sequences=1, steps=80, image_size=(8, 8), seed=11, world="hard")
    assert files(a) == files(b)
    with pytest.raises(tt.TouchtrackError, match="--force"):
        tt.simulate(a, shapes=["rect"], sequences=1, steps=80, image_size=(8, 8))
    with pytest.raises(tt.TouchtrackError, match="world"):
        tt.simulate(tmp_path / "c", world="moon")


def test_read_push_log(cli, tmp_path):
    cli("simulate-push", "--pushes", "1", "--out", tmp_path / "pushes")
    log = tt.read_push_log(tmp_path / "pushes" / "push-log" / "push_0000.json")
    assert log["format"] == "push-log" and log["probe_radius_m"] == pytest.approx(0.00475)
    assert log["tip_pose"].shape[1] == 4 and log["ft_wrench"].shape[1] == 4
    assert log["object"]["shape"] == "polygon"
    bad = tmp_path / "bad.json"
    bad.write_text('{"tip_pose": [], "object_pose": [[0, 0, 0, 0]]}')
    with pytest.raises(tt.TouchtrackError, match="tip_pose"):
        tt.read_push_log(bad)
