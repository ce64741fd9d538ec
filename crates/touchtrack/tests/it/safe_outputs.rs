//! Nothing lost, nothing silent: every repro of the data-loss and silent-input defects, run
//! against the binary. Each now gives a clear error (exit 1, no panic) or the documented safe
//! behaviour, and no existing file is lost.

use std::path::Path;
use std::process::{Command, Output};

use crate::common;

use common::{bin, copy_tree, fails, read_tree as tree, s};

fn temp_dir(name: &str) -> common::TestDir {
    common::temp_dir("safe", name)
}

fn run(args: &[&str]) -> Output {
    bin().args(args).output().unwrap()
}

fn succeeds(args: &[&str]) -> Output {
    let o = run(args);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// A tiny dataset: 4 disc sequences of 80 frames at 16×16.
fn simulate(out: &Path, seed: &str, extra: &[&str]) -> Output {
    let mut args = vec![
        "simulate",
        "--shape",
        "disc",
        "--sequences",
        "4",
        "--steps",
        "80",
        "--image-size",
        "16x16",
        "--quiet",
        "--seed",
        seed,
        "--out",
    ];
    let out = s(out);
    args.push(&out);
    args.extend_from_slice(extra);
    run(&args)
}

fn hidden_leftovers(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect()
}

#[test]
fn outputs_never_replace_inputs_or_existing_folders_without_force() {
    let d = temp_dir("outputs");
    let data = d.join("data");
    assert!(simulate(&data, "3", &[]).status.success());
    let before = tree(&data);
    // --out equal to, inside, or containing the input.
    for out in [data.clone(), data.join("report"), d.clone()] {
        let e = fails(
            &[
                "eval",
                "--data",
                &s(&data),
                "--modes",
                "oracle",
                "--out",
                &s(&out),
            ],
            "input",
        );
        assert!(e.contains("outside the inputs"), "{e}");
        fails(
            &[
                "track",
                "--data",
                &s(&data),
                "--mode",
                "oracle",
                "--out",
                &s(&out),
            ],
            "input",
        );
        fails(&["inspect", &s(&data), "--out", &s(&out)], "input");
    }
    // An existing folder or file is refused without --force.
    let existing = d.join("existing");
    std::fs::create_dir_all(&existing).unwrap();
    std::fs::write(existing.join("precious.txt"), b"keep me").unwrap();
    let file = d.join("file.txt");
    std::fs::write(&file, b"keep me too").unwrap();
    for out in [&existing, &file] {
        fails(
            &[
                "eval",
                "--data",
                &s(&data),
                "--modes",
                "oracle",
                "--split",
                "all",
                "--out",
                &s(out),
            ],
            "--force",
        );
        fails(
            &[
                "track",
                "--data",
                &s(&data),
                "--mode",
                "oracle",
                "--out",
                &s(out),
            ],
            "--force",
        );
        fails(&["inspect", &s(&data), "--out", &s(out)], "--force");
        fails(&["demo", "--out", &s(out)], "--force");
        assert!(simulate(out, "3", &[]).status.code() == Some(1));
    }
    assert_eq!(
        std::fs::read(existing.join("precious.txt")).unwrap(),
        b"keep me"
    );
    assert_eq!(std::fs::read(&file).unwrap(), b"keep me too");
    assert_eq!(tree(&data), before, "the dataset changed");
    // With --force the output is replaced whole, and nothing is left beside it.
    succeeds(&[
        "eval",
        "--data",
        &s(&data),
        "--modes",
        "oracle",
        "--split",
        "all",
        "--out",
        &s(&existing),
        "--force",
    ]);
    assert!(!existing.join("precious.txt").exists());
    assert!(existing.join("report.html").is_file());
    assert!(
        hidden_leftovers(&d).is_empty(),
        "{:?}",
        hidden_leftovers(&d)
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn simulate_never_merges_and_a_killed_run_leaves_no_dataset() {
    let d = temp_dir("simulate");
    let data = d.join("data");
    assert!(simulate(&data, "3", &[]).status.success());
    let e = String::from_utf8_lossy(&simulate(&data, "9", &[]).stderr).into_owned();
    assert!(e.contains("already exists") && e.contains("--force"), "{e}");
    // --force replaces: one sequence now, no stale files of the first run.
    let o = run(&[
        "simulate",
        "--shape",
        "disc",
        "--sequences",
        "1",
        "--steps",
        "70",
        "--image-size",
        "16x16",
        "--quiet",
        "--seed",
        "9",
        "--force",
        "--out",
        &s(&data),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!data.join("disc/seq/seq_0001.json").exists());
    assert!(!data.join("disc/seq/seq_0001").exists());
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(data.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["seed"], 9);
    assert_eq!(manifest["sequences"].as_array().unwrap().len(), 1);
    // A killed run: no dataset appears (its staging folder is hidden and never read).
    let killed = d.join("killed");
    let mut child = bin()
        .args([
            "simulate",
            "--shape",
            "all",
            "--sequences",
            "50",
            "--steps",
            "2000",
            "--quiet",
            "--out",
            &s(&killed),
        ])
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500));
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!killed.exists());
    fails(&["inspect", &s(&killed)], "not a folder");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn incomplete_datasets_are_refused_and_named() {
    let d = temp_dir("incomplete");
    let data = d.join("data");
    assert!(simulate(&data, "5", &[]).status.success());
    // No manifest (what an interrupted writer of another tool leaves).
    let broken = d.join("no-manifest");
    copy_tree(&data, &broken);
    std::fs::remove_file(broken.join("manifest.json")).unwrap();
    for args in [
        vec!["inspect".to_string(), s(&broken)],
        vec![
            "eval".into(),
            "--data".into(),
            s(&broken),
            "--modes".into(),
            "oracle".into(),
            "--out".into(),
            s(&d.join("r1")),
        ],
        vec![
            "train".into(),
            "features".into(),
            "--data".into(),
            s(&broken),
            "--out".into(),
            s(&d.join("m1")),
        ],
    ] {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        fails(&args, "no manifest.json");
    }
    // A sequence JSON missing (its PNG folder still there).
    let missing = d.join("missing-json");
    copy_tree(&data, &missing);
    std::fs::remove_file(missing.join("disc/seq/seq_0001.json")).unwrap();
    let e = fails(&["inspect", &s(&missing)], "seq_0001.json");
    assert!(e.contains("missing"), "{e}");
    // A sequence not in the manifest (a merge of two runs).
    let merged = d.join("merged");
    copy_tree(&data, &merged);
    std::fs::copy(
        merged.join("disc/seq/seq_0001.json"),
        merged.join("disc/seq/seq_0009.json"),
    )
    .unwrap();
    fails(&["inspect", &s(&merged)], "not listed in the manifest");
    // A frame count that disagrees with the manifest.
    let short = d.join("short");
    copy_tree(&data, &short);
    let m = short.join("manifest.json");
    let text = std::fs::read_to_string(&m)
        .unwrap()
        .replace("\"frames\": 80", "\"frames\": 81");
    std::fs::write(&m, text).unwrap();
    fails(&["inspect", &s(&short)], "the manifest says 81");
    // An SDF that is not this object's.
    let wrong_sdf = d.join("wrong-sdf");
    copy_tree(&data, &wrong_sdf);
    let sdf = wrong_sdf.join("disc/sdf.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&sdf).unwrap()).unwrap();
    for row in v["grid_data"].as_array_mut().unwrap() {
        for x in row.as_array_mut().unwrap() {
            *x = serde_json::json!(x.as_f64().unwrap() + 0.05);
        }
    }
    std::fs::write(&sdf, v.to_string()).unwrap();
    fails(
        &[
            "eval",
            "--data",
            &s(&wrong_sdf),
            "--modes",
            "oracle",
            "--out",
            &s(&d.join("r2")),
        ],
        "not this object's SDF",
    );
    // A sub-folder of a dataset reads through the manifest above it.
    succeeds(&[
        "inspect",
        &s(&data.join("disc")),
        "--out",
        &s(&d.join("sub-inspect")),
    ]);
    assert!(!d.join("r1").exists() && !d.join("m1").exists());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn solve_refuses_links_fifos_and_devices_and_leaves_no_temp() {
    let d = temp_dir("solve");
    let g = d.join("g.g2o");
    std::fs::write(
        &g,
        "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n",
    )
    .unwrap();
    let target = d.join("target.g2o");
    std::fs::write(&target, b"precious").unwrap();
    let link = d.join("link.g2o");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    fails(
        &["solve", &s(&g), "--out", &s(&link), "--force"],
        "symbolic link",
    );
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert_eq!(std::fs::read(&target).unwrap(), b"precious");
    let fifo = d.join("fifo");
    if Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .is_ok_and(|s| s.success())
    {
        fails(&["solve", &s(&g), "--out", &s(&fifo), "--force"], "FIFO");
        fails(
            &[
                "solve",
                &s(&g),
                "--method",
                "isam2",
                "--out",
                &s(&fifo),
                "--force",
            ],
            "FIFO",
        );
    }
    fails(
        &["solve", &s(&g), "--out", "/dev/null", "--force"],
        "device",
    );
    fails(&["solve", &s(&g), "--out", &s(&g), "--force"], "input");
    fails(&["solve", &s(&g), "--out", &s(&target)], "--force");
    succeeds(&["solve", &s(&g), "--out", &s(&target), "--force"]);
    assert!(std::fs::read_to_string(&target)
        .unwrap()
        .starts_with("VERTEX_SE2"));
    assert!(hidden_leftovers(&d).is_empty());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn bad_arguments_and_values_are_clear_errors() {
    let d = temp_dir("args");
    let data = d.join("data");
    assert!(simulate(&data, "1", &[]).status.success());
    let out = s(&d.join("out"));
    let data = s(&data);
    for (flag, value, needle) in [
        ("--relin-threshold", "-1", "--relin-threshold"),
        ("--relin-threshold", "NaN", "--relin-threshold"),
        ("--relin-skip", "0", "--relin-skip"),
        ("--sigma-scale", "0", "--sigma-scale"),
    ] {
        // `--flag=value`: clap would read a bare "-1" as a flag.
        let arg = format!("{flag}={value}");
        fails(
            &[
                "eval", "--data", &data, "--modes", "oracle", "--out", &out, &arg,
            ],
            needle,
        );
        fails(
            &[
                "track", "--data", &data, "--mode", "oracle", "--out", &out, &arg,
            ],
            needle,
        );
    }
    let sim = |extra: &[&str], needle: &str| {
        let mut args = vec!["simulate", "--out", &out];
        args.extend_from_slice(extra);
        let o = run(&args);
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{extra:?}: {e}");
        assert!(
            e.contains(needle) && !e.contains("panicked"),
            "{extra:?}: {e}"
        );
    };
    sim(&["--substeps", "5"], "--substeps 5 is out of range");
    sim(&["--steps", "18446744073709551615"], "--steps");
    sim(&["--sequences", "4294967296"], "--sequences");
    sim(&["--sequences", "1000000000"], "--sequences");
    sim(&["--steps", "900000", "--image-size", "240x320"], "GiB");
    let o = run(&[
        "train", "features", "--data", &data, "--epochs", "0", "--out", &out,
    ]);
    assert_eq!(o.status.code(), Some(2), "clap rejects --epochs 0");
    assert!(String::from_utf8_lossy(&o.stderr).contains("--epochs"));
    assert!(!d.join("out").exists());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn g2o_messages_are_short_and_exact() {
    let d = temp_dir("g2o");
    let file = |name: &str, text: &str| {
        let p = d.join(name);
        std::fs::write(&p, text).unwrap();
        s(&p)
    };
    let ok = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n";
    // A byte-order mark is not part of the first tag.
    succeeds(&["solve", &file("bom.g2o", &format!("\u{feff}{ok}"))]);
    // A huge token: the message is cut.
    let huge = format!("VERTEX_SE2 0 {} 0 0\n", "9".repeat(10 << 20));
    let e = fails(&["solve", &file("huge.g2o", &huge)], "bytes");
    assert!(e.len() < 500, "{} bytes of message", e.len());
    // Out-of-range values, for every method.
    let far = ok.replace("VERTEX_SE2 1 1 0 0", "VERTEX_SE2 1 1e308 0 0");
    let far = file("far.g2o", &far);
    for method in ["lm", "gn", "isam2"] {
        fails(&["solve", &far, "--method", method], "out of range");
    }
    let info = ok.replace(
        "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1",
        "EDGE_SE2 0 1 1 0 0 1e308 0 0 1 0 1",
    );
    fails(&["solve", &file("info.g2o", &info)], "information entry");
    // A JSON error is printed once, not twice.
    let data = d.join("data");
    assert!(simulate(&data, "2", &[]).status.success());
    std::fs::write(data.join("disc/seq/seq_0000.json"), "{ not json").unwrap();
    let e = fails(
        &["inspect", &s(&data), "--out", &s(&d.join("r"))],
        "invalid JSON",
    );
    assert_eq!(e.matches("key must be a string").count(), 1, "{e}");
    std::fs::remove_dir_all(&d).ok();
}
