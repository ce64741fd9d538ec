//! Worlds: `ideal` is the simulator as it was before worlds existed, byte for byte; other
//! worlds record what they sampled, and the estimator never reads it.

use crate::common;

use common::{ok, s, temp_dir};
use std::path::Path;

/// FNV-1a over every file but the manifest (whose description may gain fields) and the paper
/// layout's poses files (which now hold the measured sensor pose, as real recordings do, where
/// they held the true one), in path order: relative path, NUL, bytes, NUL.
fn digest(root: &Path) -> (usize, String) {
    let mut files: Vec<String> = common::read_tree(root)
        .keys()
        .map(|p| {
            p.components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect::<Vec<_>>()
                .join("/")
        })
        .filter(|p| p != "manifest.json" && !p.contains("/poses2d_episode_"))
        .collect();
    files.sort();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for b in bytes.iter().chain(std::iter::once(&0u8)) {
            h = (h ^ *b as u64).wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    for f in &files {
        eat(f.as_bytes());
        eat(&std::fs::read(root.join(f)).unwrap());
    }
    (files.len(), format!("{h:016x}"))
}

const DIGEST_FILES: usize = 756;
const DIGEST: &str = "a9034a40560d447a";

#[test]
fn the_ideal_world_is_the_simulator_before_worlds_byte_for_byte() {
    let d = temp_dir("worlds", "ideal");
    let out = d.join("ideal");
    ok(&[
        "simulate",
        "--world",
        "ideal",
        "--shape",
        "all",
        "--sequences",
        "2",
        "--steps",
        "120",
        "--image-size",
        "16x16",
        "--seed",
        "11",
        "--quiet",
        "--out",
        &s(&out),
    ]);
    // Measured with the simulator of commit 49cddf1 (before worlds): trajectories, measured
    // poses, contact flags, images, the paper layout's images and backgrounds, and SDFs.
    assert_eq!(digest(&out), (DIGEST_FILES, DIGEST.to_string()));
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_realistic_world_is_recorded_and_the_estimator_never_reads_it() {
    let d = temp_dir("worlds", "realistic");
    let (data, ideal) = (d.join("data"), d.join("ideal"));
    let sim = |out: &Path, world: &str| {
        ok(&[
            "simulate",
            "--world",
            world,
            "--shape",
            "rect",
            "--sequences",
            "2",
            "--steps",
            "200",
            "--image-size",
            "16x16",
            "--seed",
            "4",
            "--quiet",
            "--out",
            &s(out),
        ]);
    };
    sim(&data, "realistic");
    sim(&ideal, "ideal");
    let json = data.join("rect/seq/seq_0000.json");
    let mut rec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let world = rec["world"].clone();
    assert_eq!(world["level"], 0.5);
    assert_eq!(world["support"].as_array().unwrap().len(), 32);
    assert!(world["calibration_offset"].as_array().unwrap().len() == 3);
    let ideal_rec: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(ideal.join("rect/seq/seq_0000.json")).unwrap(),
    )
    .unwrap();
    assert!(ideal_rec.get("world").is_none());
    assert_ne!(
        rec["ee_poses2d__world_measured"],
        ideal_rec["ee_poses2d__world_measured"]
    );
    let eval = |out: &str| {
        let m = ok(&[
            "eval",
            "--data",
            &s(&data),
            "--split",
            "all",
            "--modes",
            "no-tactile,oracle",
            "--out",
            &s(&d.join(out)),
            "--json",
        ]);
        m["shapes"].clone()
    };
    let before = eval("r1");
    // Rewrite the recorded world: nothing the estimator reports may change.
    rec["world"] = serde_json::json!({"level": 99, "support": [], "note": "not read"});
    std::fs::write(&json, serde_json::to_string(&rec).unwrap()).unwrap();
    // The manifest's checksums would refuse the edited file; write it anew over the edit.
    let manifest = touchtrack_data::Manifest::read(&data.join("manifest.json")).unwrap();
    std::fs::remove_file(data.join("manifest.json")).unwrap();
    manifest.write(&data).unwrap();
    assert_eq!(before, eval("r2"));
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn the_robustness_sweep_tabulates_and_plots_every_mode_level_and_horizon() {
    let d = temp_dir("worlds", "sweep");
    let out = d.join("sweep");
    let v = ok(&[
        "bench",
        "robustness",
        "--levels",
        "0,1",
        "--train-sequences",
        "4",
        "--sequences",
        "1",
        "--steps",
        "100",
        "--long-sequences",
        "1",
        "--long-steps",
        "200",
        "--epochs",
        "1",
        "--image-size",
        "16x16",
        "--out",
        &s(&out),
        "--json",
    ]);
    let table = v["table"].as_array().unwrap();
    // 2 horizons × 2 levels × 3 shapes × 4 modes.
    assert_eq!(table.len(), 48, "{v}");
    for p in table {
        assert!(p["trans_mm"][0].as_f64().unwrap().is_finite(), "{p}");
    }
    assert!(out.join("robustness.png").is_file() && out.join("robustness.json").is_file());
    // The scored test datasets are not kept (5-minute streams are large) unless asked.
    assert!(!out.join("level-0.00/long").exists());
    std::fs::remove_dir_all(&d).ok();
}
