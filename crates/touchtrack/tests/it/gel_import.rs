//! Gel recordings from MCAP: a simulated sequence tracked with `--mcap` (its tactile images
//! as `CompressedImage` PNG, the sensor, the truth and the contact flag as messages) comes back
//! through `import-gel` as a dataset with the same frames, poses and images, that `eval` reads.

use crate::common;

use common::{fails, ok, s, temp_dir};
use std::path::Path;

fn seq(root: &Path) -> touchtrack_data::SeqOnDisk {
    let files = touchtrack_data::find_seq_files(root).unwrap();
    assert_eq!(files.len(), 1, "{files:?}");
    touchtrack_data::read_seq(&files[0]).unwrap()
}

#[test]
fn a_recording_in_mcap_imports_as_the_sequence_it_was() {
    let d = temp_dir("gel-import", "round-trip");
    let (data, tracked) = (d.join("data"), d.join("tracked"));
    ok(&[
        "simulate",
        "--shape",
        "disc",
        "--sequences",
        "1",
        "--steps",
        "240",
        "--image-size",
        "32x32",
        "--seed",
        "5",
        "--quiet",
        "--out",
        &s(&data),
    ]);
    ok(&[
        "track",
        "--data",
        &s(&data),
        "--split",
        "all",
        "--mode",
        "oracle",
        "--mcap",
        "--out",
        &s(&tracked),
    ]);
    let mcap = tracked.join("disc/seq/seq_0000.mcap");
    assert!(mcap.is_file(), "{}", mcap.display());
    let topics = "image=/touchtrack/tactile,sensor=/touchtrack/probe,object=/touchtrack/mocap";
    let imported = d.join("imported");
    let with_flag = format!("{topics},contact=/touchtrack/contact");
    let report = ok(&[
        "import-gel",
        &s(&mcap),
        "--topics",
        &with_flag,
        "--shape",
        "disc",
        "--size",
        "0.088",
        "--json",
        "--out",
        &s(&imported),
    ]);
    let original = seq(&data);
    let back = seq(&imported);
    let (a, b) = (&original.record, &back.record);
    assert_eq!(report[0]["frames"], a.len(), "{report}");
    assert_eq!(b.len(), a.len());
    let close = |x: &[[f64; 3]], y: &[[f64; 3]]| {
        x.iter()
            .zip(y)
            .all(|(p, q)| (0..3).all(|k| (p[k] - q[k]).abs() < 1e-9))
    };
    assert!(close(&a.obj_poses2d__world, &b.obj_poses2d__world));
    assert!(close(&a.ee_poses2d__world_measured, &b.ee_poses2d__world));
    // The MCAP's flag is the tracker's detected contact, which the import takes as recorded.
    let est: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tracked.join("disc/seq/seq_0000.json")).unwrap())
            .unwrap();
    let detected_by_tracker: Vec<u8> = est["steps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["contact_detected"].as_bool().unwrap() as u8)
        .collect();
    assert_eq!(b.contact_flag, detected_by_tracker);
    assert!(
        (b.rate_hz - a.rate_hz).abs() < 1e-6,
        "{} vs {}",
        b.rate_hz,
        a.rate_hz
    );
    for i in [0, a.len() / 2, a.len() - 1] {
        assert_eq!(
            original.image(i).unwrap(),
            back.image(i).unwrap(),
            "frame {i}"
        );
    }
    // The dataset is one like any other: eval reads it (every recording: one sequence).
    let metrics = ok(&[
        "eval",
        "--data",
        &s(&imported),
        "--split",
        "all",
        "--modes",
        "no-tactile,oracle",
        "--json",
        "--out",
        &s(&d.join("report")),
    ]);
    assert_eq!(metrics["sequences"], 1, "{metrics}");
    // The recording itself as --data: imported for the command into a scratch folder that is
    // gone when it ends, tracked to the same figures.
    let scratch_dirs = || {
        std::fs::read_dir(std::env::temp_dir())
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| {
                e.file_name()
                    .to_string_lossy()
                    .starts_with("touchtrack-import-")
            })
            .count()
    };
    let before = scratch_dirs();
    // `eval` on recordings given as --data, every mode in `modes`.
    let eval_recordings = |data: &Path, modes: &str, out: &str| {
        ok(&[
            "eval",
            "--data",
            &s(data),
            "--topics",
            &with_flag,
            "--shape",
            "disc",
            "--size",
            "0.088",
            "--split",
            "all",
            "--modes",
            modes,
            "--json",
            "--out",
            &s(&d.join(out)),
        ])
    };
    let direct = eval_recordings(&mcap, "no-tactile,oracle", "report-direct");
    for mode in ["no-tactile", "oracle"] {
        assert_eq!(
            direct["shapes"]["disc"][mode]["rmse_trans_mm_median"],
            metrics["shapes"]["disc"][mode]["rmse_trans_mm_median"],
            "{mode}"
        );
    }
    assert_eq!(scratch_dirs(), before, "the scratch folder is removed");
    // A folder of recordings: one sequence each, in file order.
    let folder = d.join("recordings");
    std::fs::create_dir_all(&folder).unwrap();
    for name in ["a.mcap", "b.mcap"] {
        std::fs::copy(&mcap, folder.join(name)).unwrap();
    }
    let both = eval_recordings(&folder, "oracle", "report-folder");
    assert_eq!(both["sequences"], 2, "{both}");
    // `fit` reads recordings given as --data the same way (a train and a validation one of
    // the 2:1:1 rule), and refuses a push-log flag beside them by name.
    for name in ["c.mcap", "d.mcap"] {
        std::fs::copy(&mcap, folder.join(name)).unwrap();
    }
    let gel_fit = |extra: &[&str], out: &str| {
        let mut args = vec![
            "fit".to_string(),
            "--data".into(),
            s(&folder),
            "--topics".into(),
            with_flag.clone(),
            "--shape".into(),
            "disc".into(),
            "--size".into(),
            "0.088".into(),
            "--max-rounds".into(),
            "1".into(),
            "--json".into(),
            "--out".into(),
            s(&d.join(out)),
        ];
        args.extend(extra.iter().map(|x| x.to_string()));
        args
    };
    let args = gel_fit(&[], "theta.json");
    let theta = ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(theta["data"]["kind"], "gel");
    assert!(
        !theta["data"]["validated_on"].as_array().unwrap().is_empty(),
        "{theta}"
    );
    assert_eq!(scratch_dirs(), before, "the scratch folder is removed");
    let args = gel_fit(&["--calib", "calib.json"], "refused.json");
    fails(
        &args.iter().map(String::as_str).collect::<Vec<_>>(),
        "--calib is for push logs (--logs)",
    );
    // The push-log estimator's flags would not reach the gel fit's tracker.
    let args = gel_fit(&["--robust", "huber"], "refused.json");
    fails(
        &args.iter().map(String::as_str).collect::<Vec<_>>(),
        "--robust is for push logs (--logs)",
    );
    fails(
        &[
            "eval",
            "--data",
            &s(&mcap),
            "--shape",
            "disc",
            "--size",
            "0.088",
            "--out",
            &s(&d.join("no-topics")),
        ],
        "needs --topics",
    );
    // Without the flag, contact comes from the images: the detector agrees with the truth.
    let detected = d.join("detected");
    ok(&[
        "import-gel",
        &s(&mcap),
        "--topics",
        topics,
        "--shape",
        "disc",
        "--size",
        "0.088",
        "--out",
        &s(&detected),
    ]);
    let c = seq(&detected).record.contact_flag;
    let agree = c
        .iter()
        .zip(&a.contact_flag)
        .filter(|(x, y)| x == y)
        .count();
    assert!(
        agree as f64 >= 0.95 * c.len() as f64,
        "{agree} of {}",
        c.len()
    );
    // What is not there is said, naming the file and the topic.
    let e = fails(
        &[
            "import-gel",
            &s(&mcap),
            "--topics",
            "image=/nope,sensor=/a,object=/b",
            "--shape",
            "disc",
            "--size",
            "0.088",
            "--out",
            &s(&d.join("bad")),
        ],
        "/nope",
    );
    assert!(e.contains("seq_0000.mcap"), "{e}");
    assert!(!d.join("bad").exists());
    std::fs::remove_dir_all(&d).ok();
}
