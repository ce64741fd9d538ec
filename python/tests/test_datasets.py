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


def test_read_push_log_reads_mcap_and_bag_recordings_as_the_json(cli, tmp_path):
    cli("simulate-push", "--pushes", "1", "--seed", "3", "--format", "all", "--out", tmp_path / "p")
    json_log = tt.read_push_log(tmp_path / "p" / "push-log" / "push_0000.json")
    for sub, ext, fmt in (("mcap", "mcap", "mcap"), ("bag", "bag", "ros1-bag")):
        log = tt.read_push_log(tmp_path / "p" / sub / f"push_0000.{ext}")
        for k in ("tip_pose", "object_pose", "ft_wrench"):
            np.testing.assert_allclose(log[k], json_log[k], atol=1e-9, err_msg=f"{sub} {k}")
        assert log["format"] == fmt and log["object"] is None
    named = tt.read_push_log(tmp_path / "p" / "mcap" / "push_0000.mcap",
                             topics="object=/object/pose,tip=/tip/pose")
    assert named["ft_wrench"].shape[0] == 0
    with pytest.raises(tt.TouchtrackError, match="/nowhere"):
        tt.read_push_log(tmp_path / "p" / "bag" / "push_0000.bag", topics="object=/nowhere,tip=/tip/pose")
    with pytest.raises(tt.TouchtrackError, match="not of a JSON log"):
        tt.read_push_log(tmp_path / "p" / "push-log" / "push_0000.json", topics="object=/a,tip=/b")
