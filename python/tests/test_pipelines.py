"""The README's pipeline block — train, evaluate, write the report from Python — runs as it
stands, and gives what the command line gives."""

import json
import os
import pathlib
import re
import subprocess

REPO = pathlib.Path(__file__).resolve().parents[2]


def readme_pipeline_block():
    text = (REPO / "README.md").read_text()
    m = re.search(r"<!-- python-pipeline -->\s*```python\n(.*?)```", text, re.S)
    assert m, "README.md has no <!-- python-pipeline --> block"
    return m.group(1)


def test_the_readme_pipeline_trains_evaluates_and_writes_a_report(tmp_path, cli):
    code = readme_pipeline_block()
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        scope = {}
        exec(compile(code, "README.md", "exec"), scope)
    finally:
        os.chdir(cwd)
    report = tmp_path / "report"
    assert (report / "report.html").is_file() and (report / "metrics.json").is_file()
    metrics = scope["metrics"]
    assert metrics == json.loads((report / "metrics.json").read_text())
    for shape in ("disc", "rect", "ellip"):
        for mode in ("no-tactile", "const", "learnt", "oracle"):
            assert metrics["shapes"][shape][mode]["rmse_trans_mm_median"] >= 0.0
    assert scope["net"]["val_mse"] > 0.0
    # The command line, on the same data and model, scores the same.
    out = cli("eval", "--data", tmp_path / "data", "--model", tmp_path / "models" / "learnt",
              "--out", tmp_path / "report_cli", "--json", json_out=True)
    assert out["shapes"] == metrics["shapes"] or _close(out["shapes"], metrics["shapes"])


def _close(a, b):
    """Timings aside, the figures agree."""
    for shape, modes in a.items():
        for mode, m in modes.items():
            for k, v in m.items():
                if "ms" in k or "runtime" in k:
                    continue
                if isinstance(v, float) and abs(v - b[shape][mode][k]) > 1e-9 * max(1.0, abs(v)):
                    return False
    return True


def test_fit_on_push_logs_writes_what_the_command_line_writes(tmp_path, cli):
    import touchtrack as tt

    cli("simulate-push", "--pushes", "4", "--seed", "31", "--out", tmp_path / "pushes")
    logs = tmp_path / "pushes" / "push-log"
    theta = tt.fit(tmp_path / "py.json", logs=[logs], max_rounds=1)
    assert json.loads((tmp_path / "py.json").read_text()) == theta
    assert theta["data"]["kind"] == "push-logs" and len(theta["data"]["validated_on"]) == 1
    out = cli("fit", "--logs", logs, "--max-rounds", "1", "--json", "--out", tmp_path / "cli.json",
              json_out=True)
    for k in ("params", "data", "default_validation_loss", "validation_loss", "rounds"):
        assert out[k] == theta[k], k
    # Both or neither is refused, by name; the file is not written over without force=.
    for bad in ({}, {"data": tmp_path, "logs": [logs]}):
        try:
            tt.fit(tmp_path / "x.json", **bad)
            raise AssertionError("accepted")
        except tt.TouchtrackError as e:
            assert "data=" in str(e) and "logs=" in str(e)
    try:
        tt.fit(tmp_path / "py.json", logs=[logs], max_rounds=1)
        raise AssertionError("overwrote")
    except tt.TouchtrackError as e:
        assert "py.json" in str(e)


def test_track_log_tracks_what_it_can_and_scores_as_the_command_line(tmp_path, cli):
    import touchtrack as tt

    cli("simulate-push", "--pushes", "2", "--seed", "32", "--out", tmp_path / "pushes")
    logs = sorted((tmp_path / "pushes" / "push-log").glob("*.json"))
    bad = tmp_path / "bad.json"
    bad.write_text("{\"tip_pose\": []}")
    batch = tt.track_log([*logs, bad], tmp_path / "py")
    assert batch["n_scored"] == 2 and batch["n_failed"] == 1
    assert str(bad) in batch["logs"][2]["file"] and batch["logs"][2]["error"]
    assert json.loads((tmp_path / "py" / "summary.json").read_text()) == batch
    out = subprocess.run([os.environ.get("TOUCHTRACK_BIN", str(REPO / "target/release/touchtrack")),
                          "track-log", "--quiet", "--json", "--out", str(tmp_path / "cli"),
                          *map(str, logs), str(bad)], capture_output=True, text=True)
    assert out.returncode == 2, out.stderr
    cli_batch = json.loads(out.stdout)
    for a, b in zip(batch["logs"][:2], cli_batch["logs"][:2]):
        rmse = lambda e: {k: m["trans_rmse_mm"] for k, m in e["metrics"]["methods"].items()}
        assert rmse(a) == rmse(b)
    try:
        tt.track_log([bad], tmp_path / "none")
        raise AssertionError("accepted")
    except tt.TouchtrackError as e:
        assert "none of the 1 logs" in str(e)
