"""The trackers from Python against the Rust command line on the same sequences."""

import json

import numpy as np
import pytest

import touchtrack as tt


def test_streaming_estimate_equals_the_command_lines(cli, small_dataset, tmp_path):
    out = tmp_path / "tracked"
    cli("track", "--data", small_dataset, "--mode", "no-tactile", "--split", "all", "--out", out, "--json",
        json_out=True)
    recordings = tt.read_dataset(small_dataset)
    assert len(recordings) == 3
    # summary.json maps each recording id (its path in the dataset) to its estimate file, and
    # states the gel contact's μ the command line fitted (its default physics slides).
    summary = json.loads((out / "summary.json").read_text())
    files = {e["id"]: e["file"] for e in summary["estimates"]}
    assert summary["physics"] == "sliding"
    mu = summary["friction"]["disc"]
    for rec in recordings:
        doc = json.loads((out / files[f"disc/seq/{pathlib_stem(rec['source'])}"]).read_text())
        steps = doc["steps"]
        n = len(steps)
        assert n == len(rec["times"]) == 300
        config = {"gel_friction": mu}
        if rec["sensor_noise"] is not None:
            config["sensor_noise"] = tuple(rec["sensor_noise"])
        tr = tt.Tracker(rec["shape"], initial_pose=tuple(rec["object"][0]), sdf=rec["sdf"], **config)
        episode = rec["episode"]
        causal = []
        for t, s in enumerate(steps):
            new_episode = t > 0 and episode[t] >= 0 and episode[t] != episode[t - 1]
            r = tr.step(tuple(rec["sensor_measured"][t]), float(rec["times"][t]), bool(s["contact_detected"]),
                        new_episode=new_episode)
            causal.append(r.pose)
        rust = np.array([s["causal"] for s in steps])
        assert np.abs(np.array(causal) - rust).max() < 1e-9
        smoothed = np.array([s["estimate"] for s in steps])
        assert np.abs(tr.trajectory() - smoothed).max() < 1e-9


def pathlib_stem(path):
    import pathlib

    return pathlib.Path(path).stem


def test_relative_poses_from_python_become_tactile_factors():
    tr = tt.Tracker("disc", initial_pose=(0.0, 0.0, 0.0))
    for t in range(60):
        contact = t >= 5
        rel = [(i, 0.0) for i in range(max(5, t - 40), t - 9)] if contact else None
        r = tr.step((-0.0881 + 0.0005 * max(t - 5, 0), 0.0, 0.0), t / 30.0, contact, relative_poses=rel)
        if contact and t >= 15:
            assert r.tactile_factors > 0
    assert tr.trajectory().shape == (60, 3)
    assert np.isfinite(tr.batch_trajectory()).all()
    # The pose's marginal covariance, from the Bayes tree's root.
    cov = np.array(r.covariance)
    assert cov.shape == (3, 3) and np.all(np.linalg.eigvalsh(cov) > 0)


def test_sliding_contact_robust_loss_and_the_tactile_check_from_python():
    def push(**config):
        tr = tt.Tracker("rect", initial_pose=(0.0, 0.0, 0.0), **config)
        flagged = 0
        for t in range(120):
            contact = t >= 10
            # Every pair says the sensor turned 0.3 rad in the object frame; it did not.
            rel = [(i, 0.3) for i in range(max(10, t - 40), t - 9)] if contact else None
            r = tr.step((-0.06 + 0.001 * t, 0.0, 0.0), t / 30.0, contact, relative_poses=rel)
            flagged += r.tactile_flagged
        return abs(tr.trajectory()[-1][2]), flagged

    trusted, none = push()
    checked, flagged = push(tactile_check_deg=8.0)
    assert none == 0 and flagged > 80 and checked < trusted
    sliding, _ = push(gel_friction=0.4, robust="huber", tactile_check_deg=8.0)
    assert np.isfinite(sliding)
    tt.Tracker("disc", (0, 0, 0), probe_radius=0.005, contact_model="sliding", friction=0.3)
    with pytest.raises(tt.TouchtrackError, match="robust"):
        tt.Tracker("disc", (0, 0, 0), robust="tukey")
    with pytest.raises(tt.TouchtrackError, match="sliding"):
        tt.Tracker("disc", (0, 0, 0), probe_radius=0.005, contact_model="rolling")


def test_a_probe_on_the_exact_limit_surface_from_python():
    def push(**config):
        tr = tt.Tracker("rect", (0.0, 0.0, 0.0), probe_radius=0.005, **config)
        for t in range(80):
            # Off the centre line: the block turns as it goes.
            tr.step((-0.055 + 0.0005 * max(t - 10, 0), 0.02, 0.0), t / 100.0, t >= 10)
        return tr.trajectory()[-1]

    ellipsoid, exact = push(), push(limit_surface="exact")
    assert np.isfinite(exact).all() and np.hypot(exact[0], exact[1]) > 0.005
    # The two surfaces turn an off-centre push differently.
    assert abs(exact[2] - ellipsoid[2]) > 1e-3
    assert push(limit_surface="ellipsoid").tolist() == ellipsoid.tolist()
    with pytest.raises(tt.TouchtrackError, match="needs probe_radius"):
        tt.Tracker("rect", (0, 0, 0), limit_surface="exact")
    with pytest.raises(tt.TouchtrackError, match="exact or ellipsoid"):
        tt.Tracker("rect", (0, 0, 0), probe_radius=0.005, limit_surface="cube")


def test_bad_input_raises_with_the_rust_message():
    with pytest.raises(tt.TouchtrackError, match="not finite"):
        tt.Tracker("disc", initial_pose=(float("nan"), 0.0, 0.0))
    with pytest.raises(tt.TouchtrackError, match="at least 3 vertices"):
        tt.Tracker({"shape": "polygon", "vertices_m": [[0, 0], [1, 1]]}, initial_pose=(0, 0, 0))
    with pytest.raises(tt.TouchtrackError, match="unknown tracker setting"):
        tt.Tracker("disc", (0, 0, 0), sigma=1.0)
    tr = tt.Tracker("rect", (0, 0, 0))
    tr.step((-0.2, 0, 0), 1.0, False)
    with pytest.raises(tt.TouchtrackError, match="not after the previous frame"):
        tr.step((-0.2, 0, 0), 0.5, False)
    with pytest.raises(tt.TouchtrackError, match="not before the step"):
        tr.step((-0.2, 0, 0), 2.0, True, relative_poses=[(5, 0.1)])
    with pytest.raises(tt.TouchtrackError):
        tt.read_dataset("/nonexistent/folder")


def test_touch_tracker_runs_a_trained_model_on_images(cli, small_dataset, tmp_path):
    model = tmp_path / "model"
    cli("train", "transform", "--data", small_dataset, "--features", "ellipse", "--out", model, "--epochs", "2", "--json",
        json_out=True)
    rec = tt.read_dataset(small_dataset)[0]
    tr = tt.TouchTracker(rec["shape"], model, tuple(rec["object"][0]))
    contacts = 0
    for t in range(len(rec["times"])):
        image = tt.read_image(rec["images"][t])
        assert image.shape == (16, 16, 3) and image.dtype == np.uint8
        r = tr.step(image, tuple(rec["sensor_measured"][t]), float(rec["times"][t]))
        contacts += r.contact
    assert contacts > 0
    assert np.isfinite(tr.trajectory()).all()
    with pytest.raises(tt.TouchtrackError, match="expected \\(H, W, 3\\)"):
        tr.step(np.zeros((16, 16, 4), dtype=np.uint8), (0, 0, 0), 1e6)
    with pytest.raises(tt.TouchtrackError):
        tt.TouchTracker("disc", tmp_path / "no-model", (0, 0, 0))


def test_fitted_params_from_a_tracker_json(tmp_path):
    theta = {
        "format": "touchtrack-tracker-params",
        "version": 1,
        "params": {
            "quasi_static": [0.25, 0.25, 0.25],
            "sdf": 0.25,
            "force_direction": 0.25,
            "tactile": 0.25,
            "limit_surface": 1.0,
            "friction": 1.0,
        },
        "method": "test",
        "data": {"kind": "gel", "source": [], "fitted_on": [], "validated_on": [], "fingerprints": []},
        "default_validation_loss": 1.0,
        "validation_loss": 1.0,
        "rounds": [],
        "seconds": 0.0,
    }
    path = tmp_path / "tracker.json"
    path.write_text(json.dumps(theta))

    def last_sigma(**config):
        tr = tt.Tracker("disc", initial_pose=(0.0, 0.0, 0.0), **config)
        for t in range(40):
            r = tr.step((-0.0881 + 0.0005 * max(t - 5, 0), 0.0, 0.0), t / 30.0, t >= 5)
        return np.sqrt(np.diag(np.array(r.covariance)))

    # Every object factor's σ × 0.25: the pose's marginal σ shrinks.
    assert np.all(last_sigma(params=str(path)) < 0.5 * last_sigma())
    theta["format"] = "other"
    path.write_text(json.dumps(theta))
    with pytest.raises(tt.TouchtrackError, match="tracker.json"):
        tt.Tracker("disc", (0, 0, 0), params=str(path))
