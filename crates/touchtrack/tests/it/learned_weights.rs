//! `touchtrack fit` from the command line: θ fitted on a gel dataset's train/validation
//! splits and on push logs, written as `tracker.json`, taken by `eval` and `track-log` with
//! `--params`, refused on the recordings it was fitted on, and reproducible.

use crate::common;

use common::{fails, ok, s, temp_dir};

fn params_of(file: &serde_json::Value) -> Vec<f64> {
    let p = &file["params"];
    let mut v: Vec<f64> = p["quasi_static"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    for k in [
        "sdf",
        "force_direction",
        "tactile",
        "gel_contact",
        "limit_surface",
        "friction",
    ] {
        v.push(p[k].as_f64().unwrap());
    }
    v
}

#[test]
fn fit_on_a_gel_dataset_writes_theta_that_eval_takes_and_refuses_on_its_own_data() {
    let dir = temp_dir("learned-weights", "gel");
    let data = s(&dir.join("data"));
    ok(&[
        "simulate",
        "--shape",
        "disc",
        "--sequences",
        "8",
        "--steps",
        "100",
        "--image-size",
        "16x16",
        "--seed",
        "23",
        "--quiet",
        "--out",
        &data,
    ]);
    let fit = |out: &str| {
        ok(&[
            "fit",
            "--data",
            &data,
            "--max-rounds",
            "1",
            "--json",
            "--out",
            out,
        ])
    };
    let (a, b) = (s(&dir.join("a.json")), s(&dir.join("b.json")));
    let file = fit(&a);
    assert_eq!(file["format"], "touchtrack-tracker-params");
    assert_eq!(file["data"]["kind"], "gel");
    assert_eq!(file["data"]["fitted_on"].as_array().unwrap().len(), 4);
    assert_eq!(file["data"]["validated_on"].as_array().unwrap().len(), 2);
    let theta = params_of(&file);
    assert!(theta.iter().all(|v| v.is_finite() && *v > 0.0), "{theta:?}");
    // Every shape's posterior is calibrated on the validation split: the scale goes on the
    // object factors' σ's where that validates better, else on the marginals θ reports.
    for (shape, p) in file["by_shape"].as_object().unwrap() {
        let ones = |k: &str| match p[k].as_array() {
            Some(a) => a.iter().all(|x| x.as_f64() == Some(1.0)),
            None => p[k].as_f64() == Some(1.0),
        };
        assert!(
            !(ones("quasi_static") && ones("sdf") && ones("covariance")),
            "{shape}: {p}"
        );
    }
    // Same data, same θ and the same search, bit for bit.
    let again = fit(&b);
    assert_eq!(params_of(&again), theta);
    assert_eq!(again["rounds"], file["rounds"]);
    // Written once: a second fit to the same file needs --force.
    fails(
        &["fit", "--data", &data, "--max-rounds", "1", "--out", &a],
        "exists",
    );
    let out = s(&dir.join("eval"));
    let eval = |split: &str, extra: &[&str]| {
        let mut args = vec![
            "eval",
            "--data",
            &data,
            "--modes",
            "no-tactile",
            "--split",
            split,
            "--params",
            &a,
            "--json",
            "--force",
            "--out",
            &out,
        ];
        args.extend(extra);
        args.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let test = eval("test", &[]);
    let scored = ok(&test.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(
        scored["shapes"]["disc"]["no-tactile"]["rmse_trans_mm_median"]
            .as_f64()
            .is_some_and(f64::is_finite)
    );
    let train = eval("train", &[]);
    fails(
        &train.iter().map(String::as_str).collect::<Vec<_>>(),
        "θ was fitted or validated on 4 of the 4 recordings",
    );
    let allowed = eval("train", &["--allow-overlap"]);
    ok(&allowed.iter().map(String::as_str).collect::<Vec<_>>());
    // With the sliding contact μ joins the search.
    let sliding = ok(&[
        "fit",
        "--data",
        &data,
        "--gel-physics",
        "sliding",
        "--max-rounds",
        "1",
        "--json",
        "--out",
        &s(&dir.join("sliding.json")),
    ]);
    assert!(
        sliding["method"].as_str().unwrap().contains("friction μ"),
        "{}",
        sliding["method"]
    );
    // The σ's by their implicit gradient: a θ as valid, reproducible, and said so.
    let implicit = |out: &str| {
        ok(&[
            "fit",
            "--data",
            &data,
            "--method",
            "implicit",
            "--max-rounds",
            "1",
            "--json",
            "--out",
            out,
        ])
    };
    let first = implicit(&s(&dir.join("implicit.json")));
    assert!(
        first["method"]
            .as_str()
            .unwrap()
            .contains("implicit differentiation"),
        "{}",
        first["method"]
    );
    let theta = params_of(&first);
    assert!(theta.iter().all(|v| v.is_finite() && *v > 0.0), "{theta:?}");
    let second = implicit(&s(&dir.join("implicit-again.json")));
    assert_eq!(params_of(&second), theta);
    fails(
        &[
            "fit",
            "--data",
            &data,
            "--method",
            "implicit",
            "--objective",
            "nll",
            "--out",
            &s(&dir.join("nll.json")),
        ],
        "--method implicit differentiates the log-rmse objective",
    );
    // A file that is not θ is refused by name.
    let bad = dir.join("bad.json");
    std::fs::write(&bad, r#"{"format": "something-else"}"#).unwrap();
    let mut args = eval("test", &[]);
    let at = args.iter().position(|x| x == &a).unwrap();
    args[at] = s(&bad);
    fails(
        &args.iter().map(String::as_str).collect::<Vec<_>>(),
        "bad.json",
    );
}

#[test]
fn fit_on_push_logs_holds_the_last_quarter_for_validation_and_track_log_refuses_them() {
    let dir = temp_dir("learned-weights", "logs");
    let sims = dir.join("sims");
    ok(&[
        "simulate-push",
        "--pushes",
        "4",
        "--seed",
        "77",
        "--out",
        &s(&sims),
    ]);
    let logs = s(&sims.join("push-log"));
    let theta = s(&dir.join("tracker.json"));
    let file = ok(&[
        "fit",
        "--logs",
        &logs,
        "--max-rounds",
        "1",
        "--json",
        "--out",
        &theta,
    ]);
    assert_eq!(file["data"]["kind"], "push-logs");
    let validated = file["data"]["validated_on"].as_array().unwrap();
    assert_eq!(validated.len(), 1, "⌈4/4⌉ held out: {file}");
    assert!(validated[0].as_str().unwrap().ends_with("push_0003.json"));
    assert_eq!(file["data"]["fitted_on"].as_array().unwrap().len(), 3);
    let out = s(&dir.join("tracked"));
    let o = common::bin()
        .args([
            "track-log",
            "--quiet",
            "--params",
            &theta,
            "--out",
            &out,
            &logs,
        ])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("θ") && e.contains("--allow-overlap"), "{e}");
    let tracked = ok(&[
        "track-log",
        "--quiet",
        "--json",
        "--params",
        &theta,
        "--allow-overlap",
        "--out",
        &out,
        &logs,
    ]);
    assert_eq!(tracked["n_scored"].as_u64(), Some(4), "{tracked}");
    // The same pushes recorded as MCAP (which does not name the object or the probe) are
    // read as `track-log` reads them, and refused there in turn.
    let mcaps = dir.join("mcaps");
    ok(&[
        "simulate-push",
        "--pushes",
        "4",
        "--seed",
        "77",
        "--format",
        "mcap",
        "--out",
        &s(&mcaps),
    ]);
    let object = [
        "--shape",
        "rect",
        "--size",
        "0.099x0.099",
        "--probe-radius",
        "0.00475",
    ];
    let recorded = s(&mcaps.join("mcap"));
    let out_mcap = s(&dir.join("tracked-mcap"));
    let theta_mcap = s(&dir.join("tracker-mcap.json"));
    let mut args = vec!["fit", "--logs", &recorded, "--max-rounds", "1", "--json"];
    args.extend(object);
    args.extend(["--out", &theta_mcap]);
    let file = ok(&args);
    let validated = file["data"]["validated_on"].as_array().unwrap();
    assert!(
        validated[0].as_str().unwrap().ends_with("push_0003.mcap"),
        "{file}"
    );
    let mut args = vec![
        "track-log",
        "--quiet",
        "--params",
        &theta_mcap,
        "--out",
        &out_mcap,
    ];
    args.extend(object);
    args.push(&recorded);
    fails(&args, "--allow-overlap");
    fails(
        &[
            "fit",
            "--logs",
            &logs,
            "--model",
            &s(&dir.join("a-model")),
            "--out",
            &s(&dir.join("x.json")),
        ],
        "--model is for a gel dataset (--data)",
    );
    fails(
        &[
            "fit",
            "--logs",
            &logs,
            "--objective",
            "nll",
            "--out",
            &s(&dir.join("x.json")),
        ],
        "--objective nll",
    );
}
