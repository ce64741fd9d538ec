//! The second bad-input sweep: output names derived from inputs, duplicate and swapped inputs,
//! push-log sanity, models used outside what they learned, unbounded inputs and messages.
//! Each test reproduces one reported defect and checks the clear error or the documented safe
//! behaviour, and that no file outside `--out` changed.

use crate::common;

use common::{bin, copy_tree, fails, ok, read_tree, s, temp_dir};
use std::path::{Path, PathBuf};
use touchtrack_data::PushLog;
use touchtrack_geometry::{ObjectOutline, OutlineBase, Polygon, Vector2};
use touchtrack_sim::{simulate_push, PushSpec};

const GROUP: &str = "second-sweep";

fn square_block() -> ObjectOutline {
    let a = 0.0495;
    let v = [(-a, -a), (a, -a), (a, a), (-a, a)].map(|(x, y)| Vector2::new(x, y));
    ObjectOutline::sharp(OutlineBase::Polygon(Polygon::new(&v).unwrap()))
}

fn good_log(seed: u64) -> PushLog {
    simulate_push(&PushSpec::mit_push_like(square_block(), 0.00475), seed).log
}

/// A push log written by hand (so values our writer would refuse go in), as JSON.
fn log_json(log: &PushLog) -> serde_json::Value {
    serde_json::json!({
        "object": log.object,
        "probe_radius_m": log.probe_radius,
        "tip_pose": log.tip.iter().map(|(t, p)| [*t, p.x, p.y, p.theta]).collect::<Vec<_>>(),
        "object_pose": log.object_pose.iter().map(|(t, p)| [*t, p.x, p.y, p.theta]).collect::<Vec<_>>(),
        "ft_wrench": log.wrench.iter().map(|(t, w)| [*t, w[0], w[1], w[2]]).collect::<Vec<_>>(),
    })
}

fn write_json(path: &Path, v: &serde_json::Value) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, serde_json::to_string(v).unwrap()).unwrap();
}

/// A small simulated gel dataset.
fn simulate(out: &Path, shape: &str, sequences: &str, seed: &str) {
    ok(&[
        "simulate",
        "--shape",
        shape,
        "--sequences",
        sequences,
        "--steps",
        "450",
        "--image-size",
        "16x16",
        "--seed",
        seed,
        "--quiet",
        "--out",
        &s(out),
    ]);
}

/// Removes a manifest's checksums (so a deliberately edited file is read, not refused).
fn drop_checksums(manifest: &Path) {
    let mut m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(manifest).unwrap()).unwrap();
    m.as_object_mut().unwrap().remove("checksums");
    std::fs::write(manifest, m.to_string()).unwrap();
}

/// A simulated disc dataset's paper layout alone under `dir/paper` (no manifest, no seq).
fn paper_copy(dir: &Path, seed: &str) -> PathBuf {
    let ds = dir.join("ds");
    simulate(&ds, "disc", "4", seed);
    let paper = dir.join("paper");
    copy_tree(&ds.join("disc"), &paper);
    std::fs::remove_dir_all(paper.join("seq")).unwrap();
    paper
}

fn run(args: &[&str]) -> std::process::Output {
    bin().args(args).output().unwrap()
}

#[test]
fn track_log_output_names_never_escape_out_and_never_collide() {
    let dir = temp_dir(GROUP, "names");
    let logs = dir.join("logs");
    let v = log_json(&good_log(11));
    let inputs: Vec<PathBuf> = [
        "...json",
        "..json",
        "a/x.json",
        "b/x.json",
        "c/x_0.json",
        "d/summary.json.json",
    ]
    .iter()
    .map(|n| logs.join(n))
    .collect();
    for p in &inputs {
        write_json(p, &v);
    }
    // Files an escaping name would overwrite: beside --out, and in its parent.
    let work = dir.join("work");
    std::fs::create_dir_all(&work).unwrap();
    for f in ["metrics.json", "trajectory.csv", "overlay.png"] {
        std::fs::write(work.join(f), b"keep").unwrap();
        std::fs::write(dir.join(f), b"keep").unwrap();
    }
    let before = read_tree(&dir);
    let out = work.join("out");
    let mut args = vec![
        "track-log".to_string(),
        "--quiet".into(),
        "--out".into(),
        s(&out),
    ];
    args.extend(inputs.iter().map(|p| s(p)));
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    ok(&argv);
    let after = read_tree(&dir);
    for (path, bytes) in &before {
        assert_eq!(after.get(path), Some(bytes), "{path:?} changed");
    }
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["n_scored"], 6);
    assert_eq!(summary["n_failed"], 0);
    let names: Vec<String> = summary["logs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["name"].as_str().unwrap().to_string())
        .collect();
    let files: Vec<String> = summary["logs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["file"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(files, inputs.iter().map(|p| s(p)).collect::<Vec<_>>());
    let distinct: std::collections::HashSet<&String> = names.iter().collect();
    assert_eq!(distinct.len(), 6, "{names:?}");
    assert!(!names.contains(&"summary.json".to_string()), "{names:?}");
    for n in &names {
        assert!(!n.starts_with('.') && !n.contains('/'), "{n}");
        assert!(out.join(n).join("metrics.json").is_file(), "{n}");
    }
    assert!(
        names.contains(&"x_0".to_string()),
        "a unique name keeps itself: {names:?}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_batch_tracks_every_log_it_can_and_reports_the_others() {
    let dir = temp_dir(GROUP, "batch");
    let good = dir.join("good.json");
    write_json(&good, &log_json(&good_log(12)));
    let bad = dir.join("bad.json");
    std::fs::write(&bad, b"{\"tip_pose\": [[0, 0, 0, 0]]").unwrap();
    let out = dir.join("out");
    let o = run(&[
        "track-log",
        "--quiet",
        "--json",
        "--out",
        &s(&out),
        &s(&good),
        &s(&bad),
    ]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        (v["n_scored"].as_u64(), v["n_failed"].as_u64()),
        (Some(1), Some(1))
    );
    assert!(v["logs"][0]["metrics"].is_object());
    assert!(v["logs"][1]["error"].as_str().unwrap().contains("bad.json"));
    assert_eq!(v["summary"].as_array().unwrap().len(), 4);
    let on_disk: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(on_disk, v);
    // None tracked: status 1 and nothing written.
    let none = dir.join("none");
    fails(
        &["track-log", "--quiet", "--out", &s(&none), &s(&bad)],
        "none of the 1 logs",
    );
    assert!(!none.exists());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn episode_estimates_of_same_named_recordings_get_a_file_each() {
    let dir = temp_dir(GROUP, "episodes");
    let one = dir.join("one");
    simulate(&one, "disc", "1", "3");
    // Two sub-folders holding one shape's recordings under the same names.
    let data = dir.join("data");
    for sub in ["a", "b"] {
        copy_tree(&one.join("disc"), &data.join(sub).join("disc"));
    }
    let seqs: Vec<(PathBuf, usize)> = ["a", "b"]
        .iter()
        .map(|sub| (data.join(sub).join("disc/seq/seq_0000.json"), 450))
        .collect();
    touchtrack_data::Manifest::new(&data, &seqs, Default::default())
        .write(&data)
        .unwrap();
    let out = dir.join("tracked");
    let v = ok(&[
        "track",
        "--data",
        &s(&data),
        "--mode",
        "oracle",
        "--split",
        "all",
        "--protocol",
        "episodes",
        "--json",
        "--out",
        &s(&out),
    ]);
    let scored = v["sequences"].as_u64().unwrap() as usize;
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    let files: Vec<&str> = summary["estimates"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["file"].as_str().unwrap())
        .collect();
    assert_eq!(files.len(), scored);
    let distinct: std::collections::HashSet<&&str> = files.iter().collect();
    assert_eq!(distinct.len(), scored, "{files:?}");
    for f in &files {
        assert!(out.join(f).is_file(), "{f}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn outputs_inside_an_input_folder_are_refused() {
    let dir = temp_dir(GROUP, "overlap");
    let logs = dir.join("logs");
    write_json(&logs.join("p.json"), &log_json(&good_log(13)));
    fails(
        &[
            "track-log",
            "--quiet",
            "--out",
            &s(&logs.join("out")),
            &s(&logs),
        ],
        "inside",
    );
    assert!(!logs.join("out").exists());
    let ds = dir.join("ds");
    simulate(&ds, "disc", "1", "4");
    let before = read_tree(&ds);
    for cmd in [
        vec![
            "eval", "--data", "DS/disc", "--split", "all", "--out", "DS/evout",
        ],
        vec![
            "track", "--data", "DS/disc", "--mode", "oracle", "--split", "all", "--out", "DS/tr",
        ],
        vec!["inspect", "DS/disc", "--out", "DS/insp"],
    ] {
        let args: Vec<String> = cmd.iter().map(|a| a.replace("DS", &s(&ds))).collect();
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        fails(&argv, "inside");
    }
    assert_eq!(read_tree(&ds), before);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_manifest_listing_a_sequence_twice_is_refused() {
    let dir = temp_dir(GROUP, "twice");
    let ds = dir.join("ds");
    simulate(&ds, "disc", "1", "5");
    let path = ds.join("manifest.json");
    let mut m: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let first = m["sequences"][0].clone();
    m["sequences"].as_array_mut().unwrap().push(first);
    std::fs::write(&path, m.to_string()).unwrap();
    let e = fails(&["inspect", &s(&ds), "--out", &s(&dir.join("i"))], "twice");
    assert!(e.contains("manifest.json"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

/// A dataset's identity: every recording's episode fingerprints and every image's checksum.
fn identity(ds: &touchtrack_data::Dataset) -> Result<Vec<u64>, touchtrack_data::DatasetError> {
    let mut out = Vec::new();
    for r in &ds.recordings {
        out.extend(&r.episode_fingerprints);
        for i in 0..r.len() {
            let img = r.image(i)?;
            out.push(u64::from_str_radix(&touchtrack_data::checksum(img.as_raw()), 16).unwrap());
        }
    }
    Ok(out)
}

#[test]
fn a_reader_racing_a_forced_replacement_never_mixes_two_datasets() {
    let dir = temp_dir(GROUP, "race");
    let (a, b) = (dir.join("a"), dir.join("b"));
    simulate(&a, "disc", "1", "6");
    simulate(&b, "disc", "1", "7");
    let opts = touchtrack_data::OpenOptions::default();
    let id_a = identity(&touchtrack_data::open(&a, &opts).unwrap()).unwrap();
    let id_b = identity(&touchtrack_data::open(&b, &opts).unwrap()).unwrap();
    assert_ne!(id_a, id_b);
    let live = dir.join("live");
    copy_tree(&a, &live);
    let rounds = 100;
    let done = std::sync::atomic::AtomicBool::new(false);
    let (mut pure, mut refused) = (0usize, 0usize);
    std::thread::scope(|scope| {
        scope.spawn(|| {
            for k in 0..rounds {
                let out =
                    touchtrack_io::OutputDir::create(&live, touchtrack_io::Overwrite::Replace)
                        .unwrap();
                copy_tree(if k % 2 == 0 { &b } else { &a }, out.path());
                out.commit().unwrap();
            }
            done.store(true, std::sync::atomic::Ordering::SeqCst);
        });
        while !done.load(std::sync::atomic::Ordering::SeqCst) || pure + refused < rounds {
            match touchtrack_data::open(&live, &opts).and_then(|ds| identity(&ds)) {
                Ok(id) => {
                    if !(id == id_a || id == id_b) {
                        let diff_a: Vec<usize> = (0..id.len().max(id_a.len()))
                            .filter(|&i| id.get(i) != id_a.get(i))
                            .collect();
                        let diff_b: Vec<usize> = (0..id.len().max(id_b.len()))
                            .filter(|&i| id.get(i) != id_b.get(i))
                            .collect();
                        panic!(
                            "a mixed answer: len {} (a {}, b {}); differs from a at {:?}, from b at {:?}",
                            id.len(),
                            id_a.len(),
                            id_b.len(),
                            &diff_a[..diff_a.len().min(10)],
                            &diff_b[..diff_b.len().min(10)]
                        );
                    }
                    pure += 1;
                }
                Err(_) => refused += 1,
            }
        }
    });
    assert!(pure + refused >= rounds);
    assert!(pure > 0, "no read succeeded ({refused} refused)");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn implausible_push_logs_are_refused_saying_what_looks_wrong() {
    let dir = temp_dir(GROUP, "plausible");
    let good = good_log(14);
    let mut cases: Vec<(&str, serde_json::Value, &str)> = Vec::new();
    let mut v = log_json(&good);
    v["tip_pose"][30][1] = serde_json::json!(1e300);
    cases.push(("tip-far", v, "beyond 100 m"));
    let mut v = log_json(&good);
    v["ft_wrench"][30][1] = serde_json::json!(1e30);
    cases.push(("force", v, "newtons"));
    let mut v = log_json(&good);
    for stream in ["tip_pose", "object_pose", "ft_wrench"] {
        for row in v[stream].as_array_mut().unwrap() {
            row[0] = serde_json::json!(row[0].as_f64().unwrap() * 1000.0);
        }
    }
    cases.push(("millis", v, "milliseconds"));
    let mut v = log_json(&good);
    v["probe_radius_m"] = serde_json::json!(0.5);
    cases.push(("probe", v, "larger than the object"));
    let mut v = log_json(&good);
    v["object"] = serde_json::json!({"shape": "polygon",
        "vertices_m": [[-1e6, -1e6], [1e6, -1e6], [1e6, 1e6], [-1e6, 1e6]]});
    cases.push(("huge", v, "sizes must be in metres"));
    let mut v = log_json(&good);
    v["object"] = serde_json::json!({"shape": "polygon",
        "vertices_m": [[0.95, 0.95], [1.05, 0.95], [1.05, 1.05], [0.95, 1.05]]});
    cases.push(("offset", v, "frame's origin"));
    let mut v = log_json(&good);
    v["object"] = serde_json::json!({"shape": "ellip", "axes_m": [0.1, 1e-9]});
    cases.push(("thin", v, "tiny axis"));
    let star: Vec<[f64; 2]> = (0..5)
        .map(|k| {
            let a = std::f64::consts::TAU * (2 * k) as f64 / 5.0;
            [0.05 * a.cos(), 0.05 * a.sin()]
        })
        .collect();
    let mut v = log_json(&good);
    v["object"] = serde_json::json!({"shape": "polygon", "vertices_m": star});
    cases.push(("star", v, "crosses itself"));
    for (name, v, want) in cases {
        let path = dir.join(format!("{name}.json"));
        write_json(&path, &v);
        let out = dir.join(format!("out-{name}"));
        let e = fails(
            &["track-log", "--quiet", "--out", &s(&out), &s(&path)],
            want,
        );
        assert!(e.contains(&format!("{name}.json")), "{name}: {e}");
        assert!(
            !e.contains("0000000000"),
            "{name}: long number printed: {e}"
        );
        assert!(!out.exists());
    }
    // A block declared at a fifth of its size tracks, with a warning in the summary.
    let mut v = log_json(&good);
    v["object"] = serde_json::json!({"shape": "rect", "size_m": [0.02, 0.02]});
    let path = dir.join("small.json");
    write_json(&path, &v);
    let out = dir.join("out-small");
    let o = run(&["track-log", "--quiet", "--out", &s(&out), &s(&path)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("warning") && err.contains("never comes within"),
        "{err}"
    );
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert!(summary["logs"][0]["warnings"][0]
        .as_str()
        .unwrap()
        .contains("never comes within"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn devices_and_unbounded_counts_are_refused_before_any_work() {
    let dir = temp_dir(GROUP, "unbounded");
    fails(&["solve", "/dev/zero"], "not a regular file");
    fails(
        &[
            "track-log",
            "--quiet",
            "--out",
            &s(&dir.join("o")),
            "/dev/zero",
        ],
        "not a regular file",
    );
    let o = run(&[
        "simulate-push",
        "--pushes",
        "18446744073709551615",
        "--out",
        &s(&dir.join("p")),
    ]);
    assert_eq!(o.status.code(), Some(2), "clap refuses it");
    assert!(!dir.join("p").exists());
    let many: Vec<String> = (0..2000)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 2000.0;
            format!("{:.6},{:.6}", 0.05 * a.cos(), 0.05 * a.sin())
        })
        .collect();
    let log = dir.join("p.json");
    write_json(&log, &log_json(&good_log(15)));
    fails(
        &[
            "track-log",
            "--quiet",
            "--shape",
            "polygon",
            "--vertices",
            &many.join(","),
            "--out",
            &s(&dir.join("q")),
            &s(&log),
        ],
        "more than the 1024",
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn messages_name_the_field_and_print_numbers_short() {
    let dir = temp_dir(GROUP, "messages");
    let log = dir.join("p.json");
    write_json(&log, &log_json(&good_log(16)));
    let out = s(&dir.join("o"));
    let e = fails(
        &[
            "track-log",
            "--probe-radius",
            "-0.001",
            "--out",
            &out,
            &s(&log),
        ],
        "≥ 0",
    );
    assert!(!e.contains("unexpected argument"), "{e}");
    let e = fails(
        &[
            "track-log",
            "--probe-radius",
            "1e300",
            "--out",
            &out,
            &s(&log),
        ],
        "larger than the object",
    );
    assert!(e.len() < 400 && !e.contains("000000000"), "{e}");
    let mut v = log_json(&good_log(16));
    v["object"] = serde_json::json!({"shape": "triangle"});
    write_json(&log, &v);
    fails(&["track-log", "--out", &out, &s(&log)], "polygon");
    // NaN in a dataset JSON: the field and row are named.
    let ds = dir.join("ds");
    simulate(&ds, "disc", "1", "8");
    let seq = ds.join("disc/seq/seq_0000.json");
    let text = std::fs::read_to_string(&seq).unwrap();
    let key = "\"obj_poses2d__world\":[[";
    let at = text.find(key).unwrap() + key.len();
    let end = at + text[at..].find(',').unwrap();
    let broken = format!("{}NaN{}", &text[..at], &text[end..]);
    std::fs::write(&seq, broken).unwrap();
    let manifest = ds.join("manifest.json");
    drop_checksums(&manifest);
    let e = fails(
        &["inspect", &s(&ds), "--out", &s(&dir.join("i"))],
        "obj_poses2d__world[0]",
    );
    assert!(e.contains("NaN"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn inspect_decodes_every_frame_and_refuses_links_out_of_the_dataset() {
    let dir = temp_dir(GROUP, "inspect");
    let ds = dir.join("ds");
    simulate(&ds, "disc", "1", "9");
    ok(&["inspect", &s(&ds), "--out", &s(&dir.join("i0"))]);
    let frame = ds.join("disc/seq/seq_0000/0010.png");
    let bytes = std::fs::read(&frame).unwrap();
    std::fs::write(&frame, &bytes[..bytes.len() / 2]).unwrap();
    fails(
        &["inspect", &s(&ds), "--out", &s(&dir.join("i1"))],
        "0010.png",
    );
    // Without checksums, the truncated PNG is still found by decoding it.
    let manifest = ds.join("manifest.json");
    drop_checksums(&manifest);
    fails(
        &["inspect", &s(&ds), "--out", &s(&dir.join("i2"))],
        "not a readable PNG",
    );
    std::fs::write(&frame, &bytes).unwrap();
    #[cfg(unix)]
    {
        let outside = dir.join("elsewhere.png");
        std::fs::write(&outside, &bytes).unwrap();
        std::fs::remove_file(&frame).unwrap();
        std::os::unix::fs::symlink(&outside, &frame).unwrap();
        fails(
            &["inspect", &s(&ds), "--out", &s(&dir.join("i3"))],
            "outside the dataset",
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_paper_layout_pose_of_1e300_is_refused_naming_the_file() {
    let dir = temp_dir(GROUP, "paper");
    // The paper layout on its own, as a user's recording comes (no manifest).
    let paper = paper_copy(&dir, "10");
    let poses = std::fs::read_dir(paper.join("test"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.is_dir())
        .unwrap();
    let file = std::fs::read_dir(&poses)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "json") && !s(p).contains("mean_std"))
        .unwrap();
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&file).unwrap()).unwrap();
    v["obj_poses2d__world"][0][0] = serde_json::json!(1e300);
    std::fs::write(&file, v.to_string()).unwrap();
    let e = fails(
        &["eval", "--data", &s(&paper), "--out", &s(&dir.join("r"))],
        "beyond 1000 m",
    );
    assert!(
        e.contains(file.file_name().unwrap().to_str().unwrap()),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn zero_epochs_and_ignored_flags_are_refused() {
    let dir = temp_dir(GROUP, "epochs");
    let out = s(&dir.join("o"));
    for args in [
        vec!["demo", "--epochs", "0", "--out", &out],
        vec!["train", "table", "--data", &out, "--feature-epochs", "0"],
        vec![
            "train",
            "transform",
            "--data",
            &out,
            "--epochs",
            "0",
            "--out",
            &out,
        ],
    ] {
        let o = run(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(String::from_utf8_lossy(&o.stderr).contains("0"), "{args:?}");
    }
    let ds = dir.join("ds");
    simulate(&ds, "disc", "4", "11");
    fails(
        &[
            "train",
            "transform",
            "--data",
            &s(&ds),
            "--features",
            "ellipse",
            "--feature-model",
            &s(&dir),
            "--out",
            &s(&dir.join("m")),
        ],
        "--feature-model is for --features keypoint",
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_disc_declared_with_a_corner_class_is_refused() {
    let dir = temp_dir(GROUP, "class");
    // The paper layout on its own, as a user's recording comes (no manifest).
    let paper = paper_copy(&dir, "12");
    let file = paper.join("object.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&file).unwrap()).unwrap();
    v["contact_class"] = serde_json::json!("rect-corners");
    std::fs::write(&file, v.to_string()).unwrap();
    fails(
        &["eval", "--data", &s(&paper), "--out", &s(&dir.join("r"))],
        "cannot occur on a disc",
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// Adds `by` to every channel of every PNG under `dir`.
fn brighten_pngs(dir: &Path, by: u8) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            brighten_pngs(&p, by);
        } else if p.extension().is_some_and(|x| x == "png") {
            let mut img = image::open(&p).unwrap().to_rgb8();
            for v in img.iter_mut() {
                *v = v.saturating_add(by);
            }
            img.save(&p).unwrap();
        }
    }
}

#[test]
fn a_model_used_outside_its_training_data_is_warned_about_or_refused() {
    let dir = temp_dir(GROUP, "domain");
    let disc = dir.join("disc");
    simulate(&disc, "disc", "4", "13");
    let model = dir.join("model");
    ok(&[
        "train",
        "transform",
        "--data",
        &s(&disc),
        "--features",
        "ellipse",
        "--epochs",
        "1",
        "--out",
        &s(&model),
    ]);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(model.join("model.safetensors"))
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(mode & 0o777, 0o644, "weights are an ordinary file");
    }
    let rect = dir.join("rect");
    simulate(&rect, "rect", "4", "14");
    let report = dir.join("report");
    ok(&[
        "eval",
        "--data",
        &s(&rect),
        "--model",
        &s(&model),
        "--modes",
        "learnt",
        "--out",
        &s(&report),
    ]);
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(report.join("metrics.json")).unwrap()).unwrap();
    let warnings = m["warnings"].to_string();
    assert!(
        warnings.contains("trained on disc only, not on rect"),
        "{warnings}"
    );
    assert!(warnings.contains("rect-edges"), "{warnings}");
    // The report states its data's world.
    assert_eq!(m["data_provenance"]["world"], "realistic");
    // Another sensor: the same recordings 60 grey levels brighter.
    let bright = dir.join("bright");
    copy_tree(&disc, &bright);
    brighten_pngs(&bright, 60);
    let manifest = touchtrack_data::Manifest::read(&bright.join("manifest.json")).unwrap();
    std::fs::remove_file(bright.join("manifest.json")).unwrap();
    manifest.write(&bright).unwrap();
    let o = run(&[
        "eval",
        "--data",
        &s(&bright),
        "--model",
        &s(&model),
        "--modes",
        "learnt",
        "--split",
        "test",
        "--out",
        &s(&dir.join("r-bright")),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("contact-free background"), "{err}");
    // Another image size is warned about (the features come from resampled images).
    let big = dir.join("big");
    ok(&[
        "simulate",
        "--shape",
        "disc",
        "--sequences",
        "4",
        "--steps",
        "450",
        "--image-size",
        "24x24",
        "--quiet",
        "--out",
        &s(&big),
    ]);
    let o = run(&[
        "eval",
        "--data",
        &s(&big),
        "--model",
        &s(&model),
        "--modes",
        "learnt",
        "--out",
        &s(&dir.join("r2")),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("trained on 16×16"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_keypoint_model_with_another_auto_encoder_is_refused() {
    let dir = temp_dir(GROUP, "features");
    let ds = dir.join("ds");
    simulate(&ds, "disc", "4", "15");
    let train_ae = |out: &Path, seed: &str| {
        ok(&[
            "train",
            "features",
            "--data",
            &s(&ds),
            "--epochs",
            "1",
            "--seed",
            seed,
            "--out",
            &s(out),
        ])
    };
    let (ae1, ae2) = (dir.join("ae1"), dir.join("ae2"));
    train_ae(&ae1, "1");
    train_ae(&ae2, "2");
    let model = dir.join("model");
    ok(&[
        "train",
        "transform",
        "--data",
        &s(&ds),
        "--features",
        "keypoint",
        "--feature-model",
        &s(&ae1),
        "--epochs",
        "1",
        "--out",
        &s(&model),
    ]);
    std::fs::remove_dir_all(model.join("features")).unwrap();
    copy_tree(&ae2, &model.join("features"));
    fails(
        &[
            "eval",
            "--data",
            &s(&ds),
            "--model",
            &s(&model),
            "--split",
            "test",
            "--out",
            &s(&dir.join("r")),
        ],
        "not the auto-encoder this transform network was trained with",
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn an_eval_scores_every_recording_it_can_and_lists_the_others() {
    let dir = temp_dir(GROUP, "eval-batch");
    let ds = dir.join("ds");
    simulate(&ds, "disc", "4", "17");
    // One image cut short, with the manifest's checksums removed so only that recording fails
    // (and only when its images are read).
    let manifest = ds.join("manifest.json");
    drop_checksums(&manifest);
    let frame = ds.join("disc/seq/seq_0002/0100.png");
    let bytes = std::fs::read(&frame).unwrap();
    std::fs::write(&frame, &bytes[..bytes.len() / 2]).unwrap();
    let out = dir.join("report");
    let o = run(&[
        "eval",
        "--data",
        &s(&ds),
        "--split",
        "all",
        "--modes",
        "no-tactile,oracle",
        "--json",
        "--out",
        &s(&out),
    ]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        (v["n_scored"].as_u64(), v["n_failed"].as_u64()),
        (Some(3), Some(1))
    );
    assert!(v["failed"][0]["id"].as_str().unwrap().ends_with("seq_0002"));
    assert!(v["failed"][0]["error"]
        .as_str()
        .unwrap()
        .contains("0100.png"));
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("Not tracked"));
    std::fs::remove_dir_all(&dir).ok();
}
