//! Pushing logs end to end: simulated pushes by a round probe, written as MIT Push JSON and as
//! our push log, read back and tracked against their motion capture; bad logs refused with the
//! file and stream named.

mod common;

use common::{fails, ok, s, temp_dir};
use std::path::Path;
use touchtrack_data::{read_push_log, write_push_log, PushLog, PushLogFormat};
use touchtrack_geometry::{ObjectOutline, OutlineBase, Polygon, Vector2};
use touchtrack_sim::{simulate_push, PushSpec};
use touchtrack_track::pushlog::{summarise, track_log, LogMethod, LogRun, LogTrackOptions};

const PROBE: f64 = 0.00475;
const SQUARE: &str = "-0.0495,-0.0495,0.0495,-0.0495,0.0495,0.0495,-0.0495,0.0495";

fn square_block() -> ObjectOutline {
    let h = 0.0495;
    let v = [(-h, -h), (h, -h), (h, h), (-h, h)].map(|(x, y)| Vector2::new(x, y));
    ObjectOutline::sharp(OutlineBase::Polygon(Polygon::new(&v).unwrap()))
}

/// Tracks `pushes` simulated pushes at `level` through both formats; the runs of the MIT Push
/// files (object and probe given by the caller) and of the push logs (object inside).
fn round_trip(level: f64, seeds: std::ops::Range<u64>, name: &str) -> (Vec<LogRun>, Vec<LogRun>) {
    let dir = temp_dir("pushing-logs", name);
    let mut spec = PushSpec::mit_push_like(square_block(), PROBE);
    spec.level = level;
    let (mut mit, mut ours) = (Vec::new(), Vec::new());
    for seed in seeds {
        let sim = simulate_push(&spec, seed);
        for (format, runs) in [
            (PushLogFormat::MitPush, &mut mit),
            (PushLogFormat::PushLog, &mut ours),
        ] {
            let path = dir.join(format!("{}-{seed}.json", format.name()));
            write_push_log(&path, &sim.log, format).unwrap();
            let log = read_push_log(&path).unwrap();
            assert_eq!(log.format, format);
            let (outline, radius) = match (&log.object, log.probe_radius) {
                (Some(o), Some(r)) => (o.outline().unwrap(), r),
                _ => (square_block(), PROBE),
            };
            runs.push(track_log(&log, &LogTrackOptions::new(outline, radius)).unwrap());
        }
    }
    (mit, ours)
}

fn median_of(runs: &[LogRun], method: LogMethod) -> (f64, f64, f64) {
    let s = summarise(runs);
    let m = s.iter().find(|m| m.method == method).unwrap();
    (
        m.median_trans_rmse_mm,
        m.median_rot_rmse_deg,
        m.median_final_trans_mm,
    )
}

#[test]
fn simulated_pushes_track_through_both_formats_and_beat_both_baselines() {
    let (mit, ours) = round_trip(0.5, 1000..1008, "realistic");
    // The two formats carry the same streams: the same estimates to the digit.
    for (a, b) in mit.iter().zip(&ours) {
        assert_eq!(a.metrics, b.metrics);
    }
    let (t, r, f) = median_of(&ours, LogMethod::Smoothed);
    assert!(
        t < 10.0 && r < 10.0 && f < 15.0,
        "estimator {t:.2} mm {r:.2}° final {f:.2} mm"
    );
    for baseline in [LogMethod::OpenLoop, LogMethod::Glued] {
        let (bt, br, _) = median_of(&ours, baseline);
        assert!(
            t < bt && r < br,
            "{}: {bt:.2} mm {br:.2}° vs {t:.2} mm {r:.2}°",
            baseline.name()
        );
    }
    let (ct, _, _) = median_of(&ours, LogMethod::Causal);
    assert!(ct < 10.0, "causal {ct:.2} mm");
}

#[test]
fn in_the_estimators_own_world_the_push_is_tracked_to_a_millimetre() {
    let (_, runs) = round_trip(0.0, 2000..2004, "ideal");
    for run in &runs {
        let m = run.metrics[1];
        assert!(m.trans_rmse_mm < 1.0 && m.rot_rmse_deg < 1.0, "{m:?}");
    }
}

#[test]
fn dropouts_are_skipped_in_scoring_and_every_contact_source_works() {
    let mut spec = PushSpec::mit_push_like(square_block(), PROBE);
    spec.level = 1.0; // three motion-capture dropouts
    let sim = simulate_push(&spec, 3000);
    assert!(!sim.world.dropouts.is_empty());
    let mut log = sim.log.clone();
    let base = LogTrackOptions::new(square_block(), PROBE);
    let run = track_log(&log, &base).unwrap();
    assert!(
        run.scored_steps < run.contact.len(),
        "dropouts leave steps unscored"
    );
    assert!(
        run.contact_source.contains("ft_wrench"),
        "{}",
        run.contact_source
    );
    // The recorded contact stream wins when there is one …
    let t = &log.tip;
    log.contact = Some(
        sim.touching
            .iter()
            .zip(t)
            .map(|(c, (t, _))| (*t, *c))
            .collect(),
    );
    let run = track_log(&log, &base).unwrap();
    assert!(run.contact_source.contains("\"contact\" stream"));
    // … and without force or contact, geometry decides.
    log.contact = None;
    log.wrench.clear();
    let run = track_log(&log, &base).unwrap();
    assert!(
        run.contact_source.contains("geometry"),
        "{}",
        run.contact_source
    );
    assert!(run.physics.contains("no force direction"));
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

#[test]
fn filtered_force_contact_finds_light_pushes_at_a_real_sensors_noise() {
    use touchtrack_track::pushlog::{contact_counts, ContactCounts, ContactSignal};
    let disc = ObjectOutline::sharp(OutlineBase::Shape(touchtrack_geometry::Shape::Disc {
        radius: 0.05,
    }));
    let (mut today, mut filtered) = (ContactCounts::default(), ContactCounts::default());
    for outline in [square_block(), disc] {
        let mut spec = PushSpec::mit_push_like(outline.clone(), PROBE);
        spec.ft_rate_hz = 100.0;
        spec.ft_sensor = Some([
            touchtrack_sim::push::REAL_FT_NOISE_N,
            touchtrack_sim::push::REAL_FT_DRIFT_N_PER_S,
        ]);
        for seed in 6000..6004 {
            let sim = simulate_push(&spec, seed);
            for (signal, counts) in [
                (ContactSignal::Force, &mut today),
                (ContactSignal::FilteredForce, &mut filtered),
            ] {
                let mut opts = LogTrackOptions::new(outline.clone(), PROBE);
                opts.contact = signal;
                let Ok(run) = track_log(&sim.log, &opts) else {
                    // Today's detector may find no contact at all at this noise.
                    assert_eq!(signal, ContactSignal::Force);
                    continue;
                };
                let first = sim
                    .log
                    .tip
                    .iter()
                    .position(|(t, _)| *t >= run.timeline.times[0])
                    .unwrap();
                let truth = &sim.touching[first..first + run.contact.len()];
                *counts = *counts + contact_counts(&run.timeline.times, &run.contact, truth, 0.025);
            }
        }
    }
    assert!(
        filtered.precision() >= 0.95 && filtered.recall() >= 0.95,
        "filtered: precision {:.3} recall {:.3}",
        filtered.precision(),
        filtered.recall()
    );
    assert!(
        filtered.recall() > today.recall(),
        "{filtered:?} vs {today:?}"
    );
}
