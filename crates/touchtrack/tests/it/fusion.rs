//! Fusion against its own physics from the command line: the sliding contact and robust
//! losses on pushing logs, the pushing benchmark, and `eval`'s sliding gel contact (μ fitted
//! on the train and validation splits) and tactile consistency check.

use crate::common;

use common::{fails, ok, s, temp_dir};
use touchtrack_track::friction::TRACKING_GRID;

#[test]
fn track_log_takes_the_sliding_contact_and_robust_losses() {
    let dir = temp_dir("fusion", "track-log");
    let sims = dir.join("sims");
    ok(&[
        "simulate-push",
        "--pushes",
        "2",
        "--seed",
        "11",
        "--out",
        &s(&sims),
    ]);
    let logs = s(&sims.join("push-log"));
    // Whether a log's physics description says `words`.
    let says = |m: &serde_json::Value, words: &str| m["physics"].as_str().unwrap().contains(words);
    let out = s(&dir.join("tracked"));
    let summary = ok(&[
        "track-log",
        "--json",
        "--quiet",
        "--physics",
        "sliding",
        "--friction",
        "0.3",
        "--robust",
        "huber",
        "--out",
        &out,
        &logs,
    ]);
    assert_eq!(summary["n_scored"].as_u64(), Some(2), "{summary}");
    for log in summary["logs"].as_array().unwrap() {
        let m = &log["metrics"];
        assert!(
            m["physics"].as_str().unwrap().contains("sliding (μ 0.30)"),
            "{m}"
        );
        // At a real sensor's noise the filtered force decides contact.
        assert!(
            m["contact_source"]
                .as_str()
                .unwrap()
                .contains("40 ms average"),
            "{m}"
        );
        // The motion cone is the ellipsoid's.
        assert!(says(m, "ellipsoidal limit surface"), "{m}");
        let smoothed = m["methods"]["smoothed"]["trans_rmse_mm"].as_f64().unwrap();
        assert!(smoothed.is_finite() && smoothed < 100.0, "{m}");
    }
    // By default: the measured force's direction on the exact limit surface, estimated with
    // the poses near the uniform pressure's it starts from (the square block's centroid and
    // c = 37.9 mm), within a few prior σ.
    let estimated = ok(&[
        "track-log",
        "--json",
        "--quiet",
        "--out",
        &s(&dir.join("estimated")),
        &logs,
    ]);
    assert_eq!(estimated["n_scored"].as_u64(), Some(2), "{estimated}");
    for log in estimated["logs"].as_array().unwrap() {
        let m = &log["metrics"];
        for words in ["measured contact", "exact limit surface", "estimated"] {
            assert!(says(m, words), "{words}: {m}");
        }
        let ls = &m["limit_surface"];
        let c = ls["c_m"].as_f64().unwrap();
        assert!((0.030..0.046).contains(&c), "{ls}");
        for x in ls["centre_of_friction_m"].as_array().unwrap() {
            assert!(x.as_f64().unwrap().abs() < 0.01, "{ls}");
        }
        let smoothed = m["methods"]["smoothed"]["trans_rmse_mm"].as_f64().unwrap();
        assert!(smoothed.is_finite() && smoothed < 100.0, "{m}");
    }
    // The paper's ellipsoid, fixed.
    let fixed = ok(&[
        "track-log",
        "--json",
        "--quiet",
        "--limit-surface",
        "ellipsoid",
        "--out",
        &s(&dir.join("fixed")),
        &logs,
    ]);
    for log in fixed["logs"].as_array().unwrap() {
        let m = &log["metrics"];
        assert!(m["limit_surface"].is_null(), "fixed: {m}");
        assert!(says(m, "ellipsoidal limit surface"), "{m}");
        assert!(m.get("force_friction").is_none(), "μ fixed: {m}");
    }
    // The contact force's μ estimated per log, from the default's 0.1.
    let friction = ok(&[
        "track-log",
        "--json",
        "--quiet",
        "--force-friction-sigma",
        "0.5",
        "--out",
        &s(&dir.join("friction")),
        &logs,
    ]);
    for log in friction["logs"].as_array().unwrap() {
        let m = &log["metrics"];
        assert!(says(m, "μ 0.10 estimated from there"), "{m}");
        let mu = m["force_friction"].as_f64().unwrap();
        assert!(mu > 0.0 && mu.is_finite(), "{m}");
        let smoothed = m["methods"]["smoothed"]["trans_rmse_mm"].as_f64().unwrap();
        assert!(smoothed.is_finite() && smoothed < 100.0, "{m}");
    }
    for bad in [
        ["--friction", "-1"],
        ["--friction", "NaN"],
        ["--quasi-static-sigma", "0"],
        ["--force-friction-sigma", "-0.1"],
    ] {
        let mut args = vec!["track-log", "--out", &out, "--force"];
        args.extend(bad);
        args.push(&logs);
        fails(&args, bad[0]);
    }
}

#[test]
fn the_pushing_benchmark_scores_every_method_against_the_true_pose() {
    let v = ok(&[
        "bench", "pushing", "--pushes", "1", "--seed", "9100", "--json",
    ]);
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 12, "six objects in two worlds");
    let pushes = v["pushes"].as_array().unwrap();
    assert_eq!(pushes.len(), 12, "one push a row");
    for p in pushes {
        assert_eq!(p["seed"].as_u64(), Some(9100), "{p}");
        let mu = p["probe_mu"].as_f64().unwrap();
        assert!((0.0..=0.4).contains(&mu), "{p}");
        for m in ["smoothed", "causal", "open_loop"] {
            assert!(p["trans_mm"][m].as_f64().unwrap() > 0.0, "{p}");
            assert!(p["rot_deg"][m].as_f64().unwrap() >= 0.0, "{p}");
        }
    }
    let sum = &v["summary"];
    assert_eq!(sum["pushes"].as_u64(), Some(12), "{sum}");
    let beats = sum["smoothed_beats_open_loop_fraction"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&beats));
    for key in [
        "median_trans_ratio_smoothed_over_open_loop",
        "smoothed_over_causal_max",
        "step_ms_p99_median",
    ] {
        assert!(sum[key].as_f64().unwrap() > 0.0, "{key}: {sum}");
    }
}

#[test]
fn eval_fits_the_sliding_friction_on_the_train_and_validation_poses_and_reports_the_check() {
    let dir = temp_dir("fusion", "eval");
    let data = dir.join("data");
    ok(&[
        "simulate",
        "--shape",
        "disc",
        "--sequences",
        "4",
        "--steps",
        "120",
        "--image-size",
        "16x16",
        "--seed",
        "5",
        "--quiet",
        "--out",
        &s(&data),
    ]);
    let run = |extra: &[&str]| {
        let (out, data_s) = (dir.join("eval"), s(&data));
        let mut args = vec![
            "eval",
            "--data",
            &data_s,
            "--modes",
            "no-tactile,oracle",
            "--json",
            "--force",
        ];
        let out_s = s(&out);
        args.extend(["--out", &out_s]);
        args.extend(extra);
        ok(&args)
    };
    let sliding = run(&[]);
    assert_eq!(sliding["physics"], "sliding", "the default");
    // Every recording's own figures, once per mode, behind the medians.
    let rows = sliding["per_recording"].as_array().unwrap();
    let modes: Vec<&str> = rows.iter().filter_map(|r| r["mode"].as_str()).collect();
    assert_eq!(rows.len() % 2, 0, "{rows:?}");
    assert!(!rows.is_empty() && modes.contains(&"oracle") && modes.contains(&"no-tactile"));
    assert!(rows.iter().all(|r| r["rmse_trans_mm"]
        .as_f64()
        .is_some_and(|v| v.is_finite() && v >= 0.0)));
    let mu = sliding["friction"]["disc"].as_f64().unwrap();
    // Fitted from the grid, or the default, which then says so where the metrics are read.
    let defaulted = sliding["friction_defaulted"].as_array().unwrap();
    let warned = sliding["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .any(|w| w.as_str().is_some_and(|w| w.contains("tell μ")));
    if defaulted.is_empty() {
        assert!(TRACKING_GRID.contains(&mu) && !warned, "{mu}");
    } else {
        assert_eq!(defaulted, &[serde_json::json!("disc")]);
        assert!(warned, "{sliding}");
    }
    // Scoring the test split, μ is fitted on the train and validation splits' poses.
    assert_eq!(
        sliding["friction_fitted_on"],
        serde_json::json!(["train", "validation"])
    );
    let given = run(&["--physics", "sliding", "--friction", "0.7"]);
    assert_eq!(given["friction"]["disc"].as_f64(), Some(0.7));
    assert_eq!(given["friction_fitted_on"], serde_json::json!([]));
    // The check reports, per shape and mode, how often it flagged the stream.
    let sticking = run(&["--physics", "sticking"]);
    assert_eq!(sticking["physics"], "sticking");
    assert!(sticking["friction"].as_object().unwrap().is_empty());
    let oracle = &sticking["shapes"]["disc"]["oracle"];
    assert!(
        oracle["tactile_flagged_steps_mean"].as_f64().is_some(),
        "{oracle}"
    );
    assert_eq!(sticking["tactile_factor"], "auto");
    let (data_s, x) = (s(&data), s(&dir.join("x")));
    fails(
        &[
            "eval",
            "--data",
            &data_s,
            "--modes",
            "no-tactile",
            "--out",
            &x,
            "--friction",
            "-0.1",
        ],
        "--friction",
    );
}
