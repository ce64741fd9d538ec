//! End-to-end tests of the `touchtrack` binary on small files it is given or makes.

use crate::common;

use common::{bin, copy_tree, read_tree};

fn temp_dir(name: &str) -> common::TestDir {
    common::temp_dir("cli", name)
}

/// A small square loop with a loop closure, vertices slightly off.
const SQUARE: &str = "\
VERTEX_SE2 0 0 0 0
VERTEX_SE2 1 1.1 0.1 1.5
VERTEX_SE2 2 1.0 1.1 3.0
VERTEX_SE2 3 -0.1 0.9 -1.6
EDGE_SE2 0 1 1 0 1.5707963267948966 100 0 0 100 0 1000
EDGE_SE2 1 2 1 0 1.5707963267948966 100 0 0 100 0 1000
EDGE_SE2 2 3 1 0 1.5707963267948966 100 0 0 100 0 1000
EDGE_SE2 3 0 1 0 1.5707963267948966 100 0 0 100 0 1000
";

#[test]
fn solve_json_has_the_documented_keys_and_writes_output() {
    let d = temp_dir("json");
    let f = d.join("square.g2o");
    std::fs::write(&f, SQUARE).unwrap();
    let out = d.join("opt.g2o");
    for method in ["lm", "gn"] {
        let o = bin()
            .args([
                "solve",
                f.to_str().unwrap(),
                "--method",
                method,
                "--json",
                "--force",
                "--out",
                out.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        for k in [
            "initial_error",
            "final_error",
            "iterations",
            "solve_seconds",
            "poses",
            "factors",
        ] {
            assert!(v.get(k).is_some(), "missing {k}");
        }
        assert_eq!(v["poses"], 4);
        assert_eq!(v["factors"], 5);
        assert!(v["final_error"].as_f64().unwrap() < 1e-9);
        assert!(v["initial_error"].as_f64().unwrap() > 1.0);
        let text = std::fs::read_to_string(&out).unwrap();
        assert_eq!(
            text.lines().filter(|l| l.starts_with("VERTEX_SE2")).count(),
            4
        );
    }
    // Text output too.
    let o = bin().args(["solve", f.to_str().unwrap()]).output().unwrap();
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(s.contains("final error") && s.contains("solve time"), "{s}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn help_mentions_the_gauge_prior() {
    let o = bin().args(["solve", "--help"]).output().unwrap();
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(s.contains("1e-6") && s.contains("prior"), "{s}");
}

#[test]
fn bad_input_is_a_clear_error_not_a_panic() {
    let d = temp_dir("bad");
    let cases: &[(&str, &str, &[&str])] = &[
        (
            "truncated.g2o",
            "VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1 1 0",
            &["truncated.g2o:2", "truncated"],
        ),
        (
            "nan.g2o",
            "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 NaN 0 0\n",
            &["nan.g2o:2", "not finite"],
        ),
        (
            "missing.g2o",
            "VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n",
            &["missing.g2o", "vertex 1"],
        ),
        (
            "indef.g2o",
            "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\nEDGE_SE2 0 1 1 0 0 1 5 0 1 0 1\n",
            &["indef.g2o:3", "positive definite"],
        ),
        (
            "garbage.g2o",
            "\u{0}\u{1}binary",
            &["garbage.g2o", "no VERTEX_SE2"],
        ),
    ];
    for (name, text, want) in cases {
        let f = d.join(name);
        std::fs::write(&f, text).unwrap();
        let o = bin()
            .args(["solve", f.to_str().unwrap(), "--json"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{name}: {err}");
        assert!(!err.contains("panicked"), "{name}: {err}");
        for w in *want {
            assert!(err.contains(w), "{name}: expected {w:?} in {err}");
        }
    }
    let o = bin()
        .args(["solve", d.join("nope.g2o").to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("nope.g2o"));
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn demo_runs_the_whole_pipeline_and_is_deterministic() {
    let d = temp_dir("demo");
    let run = |out: &std::path::Path| {
        bin()
            .args([
                "demo",
                "--sequences",
                "4",
                // Long enough for every contact class to train and validate.
                "--steps",
                "300",
                "--image-size",
                "16x16",
                "--epochs",
                "1",
                "--json",
                "--out",
                out.to_str().unwrap(),
            ])
            .output()
            .unwrap()
    };
    let a = run(&d.join("a"));
    assert!(a.status.success(), "{}", String::from_utf8_lossy(&a.stderr));
    let v: serde_json::Value = serde_json::from_slice(&a.stdout).unwrap();
    for shape in ["disc", "rect", "ellip"] {
        for mode in ["no-tactile", "const", "learnt", "oracle"] {
            let m = &v["eval"]["shapes"][shape][mode];
            assert!(
                m["rmse_trans_mm_median"].as_f64().unwrap().is_finite(),
                "{shape} {mode}: {m}"
            );
        }
    }
    // The report names where its data and model are, and which world the data came from.
    assert_eq!(
        v["eval"]["data_provenance"]["world"], "realistic",
        "{}",
        v["eval"]
    );
    assert!(v["eval"]["data"].as_str().unwrap().ends_with("a/data"));
    assert!(!v.to_string().contains(".tmp-"), "a staging path leaked");
    // Nor does any file it wrote: a model's report names the dataset where it will stay.
    let mut dirs = vec![d.join("a")];
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() {
                dirs.push(p);
            } else if p.extension().is_some_and(|e| e == "json" || e == "html") {
                let text = std::fs::read_to_string(&p).unwrap();
                assert!(!text.contains(".tmp-"), "{}: a staging path", p.display());
            }
        }
    }
    let html = std::fs::read_to_string(d.join("a/report/report.html")).unwrap();
    assert!(html.contains("realistic world"));
    // Four tracking plots, the tactile σ's reliability diagram and the per-frame stages.
    assert_eq!(html.matches("src=\"data:image/png;base64,").count(), 6);
    // The default transform network reports its own σ, calibrated per shape on the test pairs.
    assert!(v["transform"]["uncertainty"]["temperature"].is_array());
    for shape in ["disc", "rect", "ellip"] {
        let c = &v["eval"]["tactile_calibration"][shape];
        assert!(c["pairs"].as_u64().unwrap() > 0, "{shape}: {c}");
        for f in c["within_1sigma"].as_array().unwrap() {
            assert!((0.0..=1.0).contains(&f.as_f64().unwrap()));
        }
    }
    // One per-frame figure, image to pose, at the top level and per shape, with its stages.
    for k in [
        "frame_ms_median",
        "frame_ms_p99",
        "frame_ms_max",
        "frame_ms_contact_median",
        "frame_ms_contact_p99",
        "update_ms_contact_median",
        "update_ms_contact_p99",
    ] {
        let top = v[k].as_f64().unwrap_or(f64::NAN);
        assert!(
            top > 0.0 && top == v["eval"][k].as_f64().unwrap(),
            "{k}: {}",
            v[k]
        );
        for shape in ["disc", "rect", "ellip"] {
            let f = v["frame_timing_by_shape"][shape][k]
                .as_f64()
                .unwrap_or(f64::NAN);
            assert!(f > 0.0, "{shape} {k}");
        }
    }
    let stages = v["stages_ms_contact"].as_object().unwrap();
    let median_sum: f64 = stages.values().map(|s| s[0].as_f64().unwrap()).sum();
    // The stages' medians add up to about the whole frame's (medians do not add exactly).
    let whole = v["frame_ms_contact_median"].as_f64().unwrap();
    assert!(
        median_sum > 0.5 * whole && median_sum < 2.0 * whole,
        "{stages:?} vs {whole}"
    );
    assert!(html.contains("Per frame, image to pose"));
    // The class comes from the image; the labels only score it (and the detected contact).
    assert_eq!(v["eval"]["class_source"], "image");
    for shape in ["disc", "rect", "ellip"] {
        let c = &v["eval"]["perception_check"][shape];
        assert!(c["frames"].as_u64().unwrap() > 0, "{shape}: {c}");
        let share = c["contact_disagreement"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&share), "{shape}: {c}");
        if c["class_frames"].as_u64().unwrap() > 0 {
            let right = c["class_agreement"].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&right), "{shape}: {c}");
        }
    }
    // A σ scale the model's own σ would ignore is refused, not dropped silently.
    let scaled = bin()
        .args(["track", "--mode", "learnt", "--sigma-scale", "3", "--data"])
        .arg(d.join("a/data"))
        .arg("--model")
        .arg(d.join("a/models/learnt"))
        .arg("--out")
        .arg(d.join("scaled"))
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&scaled.stderr);
    assert_eq!(scaled.status.code(), Some(1), "{e}");
    assert!(e.contains("--tactile-sigma model"), "{e}");
    assert!(!d.join("scaled").exists());
    let b = run(&d.join("b"));
    assert!(b.status.success(), "{}", String::from_utf8_lossy(&b.stderr));
    // Same seed, same results (timings and paths aside).
    let strip = |o: &std::process::Output| {
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        (
            v["eval"]["shapes"].clone(),
            v["transform"]["val_mse"].clone(),
            v["eval"]["tactile_calibration"].clone(),
        )
    };
    assert_eq!(strip(&a), strip(&b));
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn isam2_replay_matches_batch_and_reports_step_times() {
    let d = temp_dir("isam2");
    let f = d.join("square.g2o");
    std::fs::write(&f, SQUARE).unwrap();
    let o = bin()
        .args(["solve", f.to_str().unwrap(), "--method", "isam2", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for k in [
        "final_error",
        "steps",
        "step_ms_median",
        "step_ms_p99",
        "step_ms_max",
        "total_seconds",
    ] {
        assert!(v.get(k).is_some(), "missing {k}");
    }
    assert_eq!(v["steps"], 4);
    assert!(v["final_error"].as_f64().unwrap() < 1e-9);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn fixed_lag_bench_prints_checkpoints() {
    let o = bin()
        .args([
            "bench",
            "fixed-lag",
            "--steps",
            "1500",
            "--lag",
            "30",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let c = v["checkpoints"].as_array().unwrap();
    assert_eq!(c.len(), 2);
    assert!(c[1]["variables"].as_u64().unwrap() <= 31);
}

#[test]
fn contact_step_bench_profiles_every_graph_and_leaves_nothing_behind() {
    let o = bin()
        .args(["bench", "contact-step", "--steps", "450", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let graphs = v.as_array().unwrap();
    assert_eq!(graphs.len(), 4);
    // The tracker's contact steps take the solver's root-extension path, unless told not to.
    let extended = |i: usize| graphs[i]["extended_root_steps"].as_u64().unwrap();
    assert_eq!(graphs[3]["graph"], "tracker (oracle, general path)");
    assert_eq!(extended(3), 0);
    assert!(2 * extended(2) > graphs[2]["contact_steps"].as_u64().unwrap());
    for g in graphs {
        let name = g["graph"].as_str().unwrap();
        assert_eq!(g["steps"], 450, "{name}");
        assert!(g["contact_steps"].as_u64().unwrap() > 0, "{name}");
        assert!(g["fronts"].as_f64().unwrap() >= 1.0, "{name}");
        assert!(g["factors_assembled"].as_f64().unwrap() > 0.0, "{name}");
        // The floor is the dense kernels' share: positive, and of the update's order. Both
        // are timings of this run (the floor's throughput is measured apart from the update),
        // so on a busy machine the floor of a small graph, ~0.6 of its median update, once
        // landed above it; the margin keeps a timing's noise from failing a correctness test
        // and still catches a floor off by an order of magnitude.
        let floor = g["floor_ms"].as_f64().unwrap();
        let update = g["contact_update_ms"][0].as_f64().unwrap();
        assert!(
            floor > 0.0 && floor < 3.0 * update,
            "{name}: {floor} {update}"
        );
        assert_eq!(g["phases_ms"].as_array().unwrap().len(), 8, "{name}");
    }
    let pid_dirs = std::fs::read_dir(std::env::temp_dir())
        .unwrap()
        .flatten()
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with("touchtrack-contact-step-")
        })
        .count();
    assert_eq!(pid_dirs, 0, "the simulated push is removed");
}

/// Incremental replays of public graphs end within 0.1% of batch LM (graphs shipped in crates/graph/tests/data).
#[test]
fn public_graph_isam2_replays_match_batch() {
    for (name, batch_lm) in [("intel.g2o", 22.502117), ("manhattan.g2o", 1774.520535)] {
        let f = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../graph/tests/data")
            .join(name);
        let o = bin()
            .args(["solve", f.to_str().unwrap(), "--method", "isam2", "--json"])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let e = v["final_error"].as_f64().unwrap();
        assert!(
            e <= batch_lm * 1.001,
            "{name}: isam2 {e} vs batch {batch_lm}"
        );
    }
}

#[test]
fn simulate_all_shapes_is_complete_and_deterministic() {
    let d = temp_dir("sim");
    let (a, b) = (d.join("a"), d.join("b"));
    for out in [&a, &b] {
        let o = bin()
            .args([
                "simulate",
                "--shape",
                "all",
                "--sequences",
                "3",
                "--seed",
                "7",
                "--quiet",
                "--out",
                out.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let (ta, tb) = (read_tree(&a), read_tree(&b));
    assert_eq!(ta.len(), tb.len());
    for (k, v) in &ta {
        assert!(tb.get(k) == Some(v), "{} differs between runs", k.display());
    }
    let o = bin()
        .args(["inspect", a.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["sequences"], 9);
    assert_eq!(v["frames"], 9 * 450);
    let eps = v["episodes_per_sequence"].as_object().unwrap();
    assert!(eps.keys().all(|k| k == "2" || k == "3"), "{eps:?}");
    for c in ["disc", "rect-edges", "rect-corners", "ellip"] {
        assert!(
            v["class_histogram"][c].as_u64().unwrap_or(0) > 0,
            "no {c} contacts"
        );
    }
    let inspected = a.with_file_name("a-inspect");
    assert!(
        inspected.join("contact_sheet.png").is_file()
            && inspected.join("trajectories.png").is_file()
    );
    for shape in ["disc", "rect", "ellip"] {
        assert!(a.join(shape).join("sdf.json").is_file());
        // The paper's layout by the 2:1:1 rule (sequences 0, 1 train, 2 validates), the poses
        // JSON and the sensor background inside each episode folder as the paper's writer has
        // them, and what the object is beside them.
        let root = a.join(shape);
        assert!(
            root.join("train").is_dir()
                && root.join("val").is_dir()
                && root.join("object.json").is_file()
        );
        let ep = std::fs::read_dir(root.join("val"))
            .unwrap()
            .next()
            .unwrap()
            .unwrap()
            .path();
        let n: usize = ep.file_name().unwrap().to_str().unwrap()[8..]
            .parse()
            .unwrap();
        assert!(
            ep.join(format!("poses2d_episode_{n:04}.json")).is_file(),
            "{}",
            ep.display()
        );
        assert!(ep.join("mean_std_img.json").is_file());
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn inspect_reports_bad_datasets_clearly() {
    let d = temp_dir("inspect-bad");
    let o = bin()
        .args(["inspect", d.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no manifest.json"));
    let d = d.join("ds");
    let o = bin()
        .args([
            "simulate",
            "--shape",
            "disc",
            "--sequences",
            "1",
            "--steps",
            "80",
            "--quiet",
            "--out",
            d.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_file(d.join("disc/seq/seq_0000/0040.png")).unwrap();
    let o = bin()
        .args(["inspect", d.to_str().unwrap()])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("0040.png") && e.contains("missing"), "{e}");
    let o = bin()
        .args([
            "simulate",
            "--image-size",
            "64by64",
            "--out",
            d.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("WxH"));
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn train_commands_run_end_to_end_on_a_tiny_dataset() {
    let d = temp_dir("train");
    let data = d.join("data");
    let o = bin()
        .args([
            "simulate",
            "--shape",
            "all",
            "--sequences",
            "4",
            "--steps",
            "300",
            "--image-size",
            "16x16",
            "--seed",
            "3",
            "--quiet",
            "--out",
            data.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let ae = d.join("ae");
    let o = bin()
        .args([
            "train",
            "features",
            "--data",
            data.to_str().unwrap(),
            "--out",
            ae.to_str().unwrap(),
            "--epochs",
            "1",
            "--max-per-sequence",
            "40",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["training"]["keypoint_gel_correlation"].as_f64().is_some());
    assert!(ae.join("model.safetensors").is_file() && ae.join("config.json").is_file());
    let tf = d.join("tf");
    let o = bin()
        .args([
            "train",
            "transform",
            "--data",
            data.to_str().unwrap(),
            "--features",
            "keypoint",
            "--feature-model",
            ae.to_str().unwrap(),
            "--out",
            tf.to_str().unwrap(),
            "--epochs",
            "2",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(
        v["val_mse"].as_f64().unwrap().is_finite()
            && v["const_val_mse"].as_f64().unwrap().is_finite()
    );
    // The default network reports its own σ, calibrated on the validation split.
    let cal = &v["validation_calibration"];
    assert_eq!(cal["within_1sigma"].as_array().unwrap().len(), 3, "{v}");
    assert!(v["uncertainty"]["design_effect"].is_array(), "{v}");
    // Simulated data records poses and shapes: the gel-contact readout is fitted, with a
    // validated σ and design effect for the classes with enough frames.
    let classes = v["gel_contact"]["classes"].as_array().expect("a readout");
    assert!(
        classes
            .iter()
            .any(|c| c["sigma"].as_f64().is_some_and(|s| s > 0.0)
                && c["design_effect"].as_f64().is_some_and(|d| d >= 1.0)),
        "{v}"
    );
    // The table gains NLL and coverage tables, with a value for every β-NLL row.
    let o = bin()
        .args([
            "train",
            "table",
            "--data",
            data.to_str().unwrap(),
            "--feature-model",
            ae.to_str().unwrap(),
            "--epochs",
            "1",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for table in ["nll_table", "within_1sigma_table", "within_2sigma_table"] {
        let row = &t[table]["nonlinear, learnt, β-NLL"]["combined"];
        assert!(row.as_f64().is_some_and(f64::is_finite), "{table}: {t}");
    }
    // Keypoint features without a feature model, or with a transform model in its place, are errors.
    let o = bin()
        .args([
            "train",
            "transform",
            "--data",
            data.to_str().unwrap(),
            "--features",
            "keypoint",
            "--out",
            tf.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("--feature-model"));
    let o = bin()
        .args([
            "train",
            "transform",
            "--data",
            data.to_str().unwrap(),
            "--features",
            "keypoint",
            "--feature-model",
            tf.to_str().unwrap(),
            "--out",
            d.join("x").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("not a keypoint auto-encoder"), "{e}");
    track_and_eval_on(&d, &data, &ae, &tf);
    std::fs::remove_dir_all(&d).ok();
}

/// `track` and `eval` with a trained model, and their bad inputs.
fn track_and_eval_on(
    d: &std::path::Path,
    data: &std::path::Path,
    ae: &std::path::Path,
    tf: &std::path::Path,
) {
    let s = |p: &std::path::Path| p.to_str().unwrap().to_string();
    let report = d.join("report");
    let o = bin()
        .args([
            "eval",
            "--data",
            &s(data),
            "--model",
            &s(tf),
            "--out",
            &s(&report),
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for k in ["runtime_ms_median", "runtime_ms_p99"] {
        assert!(v[k].as_f64().unwrap() > 0.0, "{k}");
    }
    for shape in ["disc", "rect", "ellip"] {
        for mode in ["no-tactile", "const", "learnt", "oracle"] {
            let m = &v["shapes"][shape][mode];
            assert_eq!(m["sequences"], 1, "{shape} {mode}");
            for k in [
                "rmse_trans_mm_median",
                "rmse_trans_axis_mm_median",
                "rmse_rot_deg_median",
                "causal_trans_mm_median",
                "causal_rot_deg_median",
            ] {
                assert!(m[k].as_f64().unwrap().is_finite(), "{shape} {mode} {k}");
            }
            // The per-axis figure is the Euclidean one over √2.
            let (e, a) = (
                m["rmse_trans_mm_median"].as_f64().unwrap(),
                m["rmse_trans_axis_mm_median"].as_f64().unwrap(),
            );
            assert!((e / a - 2f64.sqrt()).abs() < 1e-9, "{e} {a}");
        }
    }
    for f in [
        "report.html",
        "metrics.json",
        "trajectories.png",
        "error_over_time.png",
        "final_errors.png",
        "runtime.png",
    ] {
        assert!(report.join(f).is_file(), "{f}");
    }
    let tracked = d.join("tracked");
    let o = bin()
        .args([
            "track",
            "--data",
            &s(data),
            "--model",
            &s(tf),
            "--mode",
            "oracle",
            "--out",
            &s(&tracked),
            "--split",
            "all",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let est: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(tracked.join("rect/seq/seq_0001.json")).unwrap(),
    )
    .unwrap();
    let steps = est["steps"].as_array().unwrap();
    assert_eq!(steps.len(), 300);
    // Each step says whether the tactile stream was flagged at it.
    assert!(
        steps.iter().all(|r| r["tactile_flagged"].is_boolean()),
        "every step has tactile_flagged"
    );
    assert!(tracked.join("summary.json").is_file());

    let fails = |args: &[&str], needle: &str, out: &std::path::Path| {
        let o = bin().args(args).output().unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {e}");
        assert!(e.contains(needle), "{args:?}: expected {needle:?} in {e}");
        assert!(!e.contains("panicked"), "{e}");
        assert!(!out.exists(), "{args:?} left {}", out.display());
    };
    let out = d.join("never");
    // A model for another feature type (an auto-encoder is not a transform network).
    fails(
        &[
            "eval",
            "--data",
            &s(data),
            "--model",
            &s(ae),
            "--out",
            &s(&out),
        ],
        "not a transform network",
        &out,
    );
    // A missing weights file.
    let broken = d.join("broken-model");
    std::fs::create_dir_all(broken.join("features")).unwrap();
    std::fs::copy(tf.join("config.json"), broken.join("config.json")).unwrap();
    for f in ["config.json", "model.safetensors"] {
        std::fs::copy(tf.join("features").join(f), broken.join("features").join(f)).unwrap();
    }
    fails(
        &[
            "eval",
            "--data",
            &s(data),
            "--model",
            &s(&broken),
            "--out",
            &s(&out),
        ],
        "weights file is missing",
        &out,
    );
    // Learnt mode without a model.
    fails(
        &[
            "track",
            "--data",
            &s(data),
            "--mode",
            "learnt",
            "--out",
            &s(&out),
        ],
        "needs --model",
        &out,
    );
    // A corrupt image.
    let bad = d.join("bad-data");
    copy_tree(data, &bad);
    let png = bad.join("rect/seq/seq_0003/0100.png");
    std::fs::write(&png, b"not a png").unwrap();
    // The other recordings are scored; the broken one is listed, and the status says so.
    let partial = d.join("partial");
    let o = bin()
        .args([
            "eval",
            "--data",
            &s(&bad),
            "--model",
            &s(tf),
            "--json",
            "--out",
            &s(&partial),
        ])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("0100.png") && !e.contains("panicked"), "{e}");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["n_failed"], 1);
    assert!(v["failed"][0]["id"].as_str().unwrap().ends_with("seq_0003"));
    // An empty sequence.
    let empty = d.join("empty-data");
    copy_tree(data, &empty);
    let json = empty.join("disc/seq/seq_0001.json");
    let mut rec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for (_, v) in rec.as_object_mut().unwrap().iter_mut() {
        if v.as_array().is_some_and(|a| a.len() == 300) {
            *v = serde_json::json!([]);
        }
    }
    std::fs::write(&json, serde_json::to_string(&rec).unwrap()).unwrap();
    fails(
        &[
            "eval",
            "--data",
            &s(&empty),
            "--model",
            &s(tf),
            "--out",
            &s(&out),
        ],
        "seq_0001.json",
        &out,
    );
    // A failed run keeps an earlier report whole.
    let before = std::fs::read(report.join("report.html")).unwrap();
    let o = bin()
        .args([
            "eval",
            "--data",
            &s(&empty),
            "--model",
            &s(tf),
            "--out",
            &s(&report),
            "--force",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("seq_0001.json"));
    assert_eq!(std::fs::read(report.join("report.html")).unwrap(), before);
    fit_with_a_model_from_elsewhere(d, tf);
}

/// `fit` with a model trained on another dataset measures the posterior on the train split
/// too (the network has not seen it), and says so; with the model's own data it cannot.
fn fit_with_a_model_from_elsewhere(d: &std::path::Path, tf: &std::path::Path) {
    let s = |p: &std::path::Path| p.to_str().unwrap().to_string();
    let other = d.join("other");
    let o = bin()
        .args([
            "simulate",
            "--shape",
            "disc",
            "--sequences",
            "4",
            "--steps",
            "300",
        ])
        .args([
            "--image-size",
            "16x16",
            "--seed",
            "5",
            "--quiet",
            "--out",
            &s(&other),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let fit = |data: &std::path::Path, out: &str| {
        let o = bin()
            .args([
                "fit",
                "--data",
                &s(data),
                "--model",
                &s(tf),
                "--max-rounds",
                "1",
            ])
            .args(["--json", "--out", &s(&d.join(out))])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        v["method"].as_str().unwrap().to_string()
    };
    let method = fit(&other, "theta-other.json");
    assert!(
        method.contains("the 2 train recordings the network neither trained nor calibrated on"),
        "{method}"
    );
    let own = fit(&d.join("data"), "theta-own.json");
    assert!(!own.contains("neither trained nor calibrated"), "{own}");
}
