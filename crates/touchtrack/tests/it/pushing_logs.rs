//! Pushing logs on the command line: `simulate-push` and `track-log` end to end, and bad logs
//! refused with the file and stream named (the library's round trip and contact detector are
//! tested in `crates/track/tests/pushing_logs.rs`).

use crate::common;

use common::{fails, ok, s, temp_dir};
use std::path::Path;
use touchtrack_data::{write_push_log, PushLog, PushLogFormat};
use touchtrack_geometry::{ObjectOutline, OutlineBase, Polygon, Vector2};
use touchtrack_sim::{simulate_push, PushSpec};

const PROBE: f64 = 0.00475;
const SQUARE: &str = "-0.0495,-0.0495,0.0495,-0.0495,0.0495,0.0495,-0.0495,0.0495";

fn square_block() -> ObjectOutline {
    let h = 0.0495;
    let v = [(-h, -h), (h, -h), (h, h), (-h, h)].map(|(x, y)| Vector2::new(x, y));
    ObjectOutline::sharp(OutlineBase::Polygon(Polygon::new(&v).unwrap()))
}

fn write_log(dir: &Path, name: &str, log: &PushLog) -> std::path::PathBuf {
    let p = dir.join(name);
    write_push_log(&p, log, PushLogFormat::PushLog).unwrap();
    p
}

#[test]
fn track_log_and_simulate_push_from_the_command_line() {
    let dir = temp_dir("pushing-logs", "cli");
    let sims = dir.join("sims");
    ok(&[
        "simulate-push",
        "--pushes",
        "2",
        "--seed",
        "7",
        "--out",
        &s(&sims),
    ]);
    for f in [
        "worlds.json",
        "mit-push/push_0000.json",
        "push-log/push_0001.json",
    ] {
        assert!(sims.join(f).is_file(), "{f}");
    }
    let mit = s(&sims.join("mit-push"));
    // MIT Push files name no object: the flags must.
    let err = fails(&["track-log", "--out", &s(&dir.join("x")), &mit], "--shape");
    assert!(err.contains("push_0000.json"), "{err}");
    let out = dir.join("tracked");
    let flags = [
        "--shape",
        "polygon",
        "--vertices",
        SQUARE,
        "--probe-radius",
        "0.00475",
    ];
    let mut args = vec!["track-log", "--json", "--quiet", "--out"];
    let out_s = s(&out);
    args.push(&out_s);
    args.extend(flags);
    args.push(&mit);
    let summary = ok(&args);
    assert_eq!(
        summary["summary"]
            .as_array()
            .expect("stdout is the JSON summary")
            .len(),
        4
    );
    assert_eq!(
        (summary["n_scored"].as_u64(), summary["n_failed"].as_u64()),
        (Some(2), Some(0))
    );
    for f in [
        "summary.json",
        "push_0000/trajectory.csv",
        "push_0000/overlay.png",
        "push_0001/metrics.json",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let csv = std::fs::read_to_string(out.join("push_0000/trajectory.csv")).unwrap();
    assert!(csv.starts_with("t,tip_x,tip_y,contact,truth_x"));
    // Every smoothed pose carries its marginal σ, positive and finite.
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = header
        .iter()
        .position(|h| *h == "smoothed_sigma_theta")
        .unwrap();
    let last: Vec<&str> = csv.lines().last().unwrap().split(',').collect();
    let sigma: f64 = last[col].parse().unwrap();
    assert!(sigma.is_finite() && sigma > 0.0, "{sigma}");
    // An existing output is kept unless --force.
    fails(
        &["track-log", "--out", &out_s, &s(&sims.join("push-log"))],
        "--force",
    );
}

#[test]
fn bad_logs_are_refused_naming_the_file_and_the_stream() {
    let dir = temp_dir("pushing-logs", "bad");
    let sim = simulate_push(&PushSpec::mit_push_like(square_block(), PROBE), 4000);
    let good = sim.log.clone();
    let mut cases: Vec<(&str, PushLog, &str)> = Vec::new();
    let mut l = good.clone();
    l.object_pose.clear();
    cases.push(("empty", l, "\"object_pose\" is empty"));
    let mut l = good.clone();
    l.tip.swap(10, 11);
    cases.push(("unsorted", l, "\"tip_pose\": row 11"));
    let mut l = good.clone();
    l.wrench[5].0 = l.wrench[4].0;
    cases.push(("duplicate", l, "duplicate"));
    let mut l = good.clone();
    l.object_pose[3].1.x = f64::NAN;
    cases.push(("nan", l, "\"object_pose\": row 3"));
    // The probe moves away from the object: no force, no contact.
    let mut l = good.clone();
    let start = l.tip[0].1;
    for (k, (_, p)) in l.tip.iter_mut().enumerate() {
        *p = touchtrack_geometry::Pose2::new(start.x - 1e-4 * k as f64, start.y, 0.0);
    }
    for (_, w) in l.wrench.iter_mut() {
        *w = [0.0; 3];
    }
    cases.push(("never", l, "never touches"));
    // Motion capture stops a fifth of the way in.
    let mut l = good.clone();
    let n = l.object_pose.len() / 5;
    l.object_pose.truncate(n);
    cases.push(("short", l, "\"object_pose\" ends at"));
    for (name, log, want) in cases {
        let path = dir.join(format!("{name}.json"));
        // Written by hand where our writer would refuse the values.
        let text = serde_json::to_string(&serde_json::json!({
            "object": log.object,
            "probe_radius_m": log.probe_radius,
            "tip_pose": log.tip.iter().map(|(t, p)| [*t, p.x, p.y, p.theta]).collect::<Vec<_>>(),
            "object_pose": log.object_pose.iter().map(|(t, p)| [*t, p.x, p.y, p.theta]).collect::<Vec<_>>(),
            "ft_wrench": log.wrench.iter().map(|(t, w)| [*t, w[0], w[1], w[2]]).collect::<Vec<_>>(),
        }))
        .unwrap()
        .replace("null", "NaN");
        std::fs::write(&path, text).unwrap();
        let out = s(&dir.join(format!("out-{name}")));
        let err = fails(&["track-log", "--quiet", "--out", &out, &s(&path)], want);
        assert!(err.contains(&format!("{name}.json")), "{name}: {err}");
        assert!(
            !dir.join(format!("out-{name}")).exists(),
            "{name}: no output on failure"
        );
    }
    // The good one goes through.
    let path = write_log(&dir, "good.json", &good);
    ok(&[
        "track-log",
        "--quiet",
        "--out",
        &s(&dir.join("out-good")),
        &s(&path),
    ]);
}
