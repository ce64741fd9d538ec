//! Datasets end to end: the paper's layout alone trains and evaluates, splits keep reports off
//! the data a model has seen, and a model trained at 64×64 tracks 240×320 recordings.

use crate::common;

use common::{copy_tree, fails, ok, s, temp_dir};
use std::path::Path;

fn simulate(out: &Path, extra: &[&str]) {
    let mut args = vec!["simulate", "--shape", "disc", "--quiet", "--out"];
    let out = s(out);
    args.push(&out);
    args.extend_from_slice(extra);
    ok(&args);
}

/// The simulated dataset with its `seq` folders and manifest deleted: the paper's layout only.
fn paper_only(data: &Path, to: &Path) {
    copy_tree(data, to);
    std::fs::remove_dir_all(to.join("disc/seq")).unwrap();
    std::fs::remove_file(to.join("manifest.json")).unwrap();
}

#[test]
fn the_paper_layout_alone_trains_and_evaluates_and_seen_data_is_fails() {
    let d = temp_dir("datasets", "paper");
    let (data, paper, tf) = (d.join("data"), d.join("paper"), d.join("tf"));
    simulate(
        &data,
        &[
            "--sequences",
            "4",
            "--steps",
            "300",
            "--image-size",
            "16x16",
            "--seed",
            "5",
        ],
    );
    paper_only(&data, &paper);
    let v = ok(&[
        "train",
        "transform",
        "--data",
        &s(&paper),
        "--features",
        "ellipse",
        "--epochs",
        "3",
        "--out",
        &s(&tf),
        "--json",
    ]);
    assert_eq!(v["layout"], "paper");
    assert!(v["pairs"].as_str().unwrap().contains("[10, 50]"), "{v}");
    assert!(v["paper_metric"].as_f64().unwrap().is_finite());
    let report = d.join("report");
    let m = ok(&[
        "eval",
        "--data",
        &s(&paper),
        "--model",
        &s(&tf),
        "--protocol",
        "episodes",
        "--modes",
        "learnt,no-tactile",
        "--out",
        &s(&report),
        "--json",
    ]);
    assert_eq!(
        (m["split"].as_str(), m["layout"].as_str()),
        (Some("test"), Some("paper"))
    );
    let ids: Vec<String> = m["recordings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_str().unwrap().to_string())
        .collect();
    assert!(
        !ids.is_empty() && ids.iter().all(|i| i.starts_with("disc/test/episode_")),
        "{ids:?}"
    );
    assert!(m["shapes"]["disc"]["learnt"]["rmse_trans_mm_median"]
        .as_f64()
        .unwrap()
        .is_finite());
    let html = std::fs::read_to_string(report.join("report.html")).unwrap();
    assert!(
        html.contains("test split") && html.contains(&ids[0]),
        "the report states its split"
    );
    // The validation split calibrated the model: refused unless allowed.
    let out = d.join("never");
    let args = [
        "eval",
        "--data",
        &s(&paper),
        "--model",
        &s(&tf),
        "--protocol",
        "episodes",
        "--split",
        "validation",
        "--out",
        &s(&out),
    ];
    fails(&args, "trained or calibrated on");
    assert!(!out.exists());
    let mut allowed = args.to_vec();
    allowed.extend(["--allow-overlap", "--json"]);
    assert_eq!(ok(&allowed)["overlap_allowed"], true);
    // The same episodes in the seq layout are recognised as seen too (fingerprints, not paths).
    fails(
        &[
            "eval",
            "--data",
            &s(&data),
            "--model",
            &s(&tf),
            "--split",
            "all",
            "--out",
            &s(&d.join("n2")),
        ],
        "trained or calibrated on",
    );
    // The paper's composed test sequences on the seq layout's test episodes.
    let m = ok(&[
        "eval",
        "--data",
        &s(&data),
        "--protocol",
        "composed",
        "--compose-steps",
        "60",
        "--split",
        "all",
        "--modes",
        "no-tactile",
        "--out",
        &s(&d.join("composed")),
        "--json",
    ]);
    assert_eq!(m["protocol"], "composed");
    assert!(
        m["recordings"][0]["parts"].as_array().unwrap().len() == 3,
        "{m}"
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_model_trained_at_64_tracks_240x320_recordings() {
    let d = temp_dir("datasets", "sizes");
    let (small, big, bigp) = (d.join("small"), d.join("big"), d.join("bigp"));
    simulate(
        &small,
        &[
            "--sequences",
            "4",
            "--steps",
            "200",
            "--image-size",
            "64x64",
            "--seed",
            "2",
        ],
    );
    simulate(
        &big,
        &[
            "--sequences",
            "1",
            "--steps",
            "260",
            "--image-size",
            "240x320",
            "--seed",
            "8",
        ],
    );
    paper_only(&big, &bigp);
    let (ae, tf) = (d.join("ae"), d.join("tf"));
    ok(&[
        "train",
        "features",
        "--data",
        &s(&small),
        "--epochs",
        "1",
        "--max-per-sequence",
        "20",
        "--out",
        &s(&ae),
    ]);
    ok(&[
        "train",
        "transform",
        "--data",
        &s(&small),
        "--features",
        "keypoint",
        "--feature-model",
        &s(&ae),
        "--epochs",
        "2",
        "--out",
        &s(&tf),
    ]);
    for data in [&big, &bigp] {
        let m = ok(&[
            "eval",
            "--data",
            &s(data),
            "--model",
            &s(&tf),
            "--split",
            "all",
            "--protocol",
            "episodes",
            "--modes",
            "learnt",
            "--tactile-sigma",
            "paper",
            "--out",
            &s(&d.join("r").join(data.file_name().unwrap())),
            "--json",
        ]);
        let learnt = &m["shapes"]["disc"]["learnt"];
        assert!(
            learnt["rmse_trans_mm_median"].as_f64().unwrap().is_finite(),
            "{m}"
        );
        assert!(
            learnt["tactile_factors_mean"].as_f64().unwrap() > 0.0,
            "{m}"
        );
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn episodes_too_short_for_the_loader_are_not_missing_from_the_manifest() {
    // Short sequences leave contact episodes under 5 images: the manifest lists what was
    // written, the loader skips them, and opening the paper layout notes it without an error.
    let d = temp_dir("datasets", "short-episodes");
    let data = d.join("data");
    simulate(
        &data,
        &[
            "--sequences",
            "2",
            "--steps",
            "150",
            "--image-size",
            "16x16",
            "--seed",
            "3",
        ],
    );
    let opts = touchtrack_data::OpenOptions {
        layout: Some(touchtrack_data::Layout::Paper),
        shape: None,
        contact_class: None,
        split_rule: touchtrack_data::SplitRule::default(),
    };
    let ds = touchtrack_data::open(&data.join("disc"), &opts).unwrap();
    assert!(
        ds.notes.iter().any(|n| n.contains("fewer than 5 images")),
        "{:?}",
        ds.notes
    );
}
