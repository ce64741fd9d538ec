//! The tracker against what a live robot sends: a pose glitch, NaN, time going backwards, a
//! dropped frame. Each is an error that leaves the tracker unchanged, or a rejected input that
//! does not poison the trajectory.

use std::sync::Arc;
use touchtrack_geometry::{Pose2, Shape};
use touchtrack_sim::{simulate_sequence, Sequence, SequenceConfig};
use touchtrack_track::{
    trajectory_error, NoTactile, OracleTactile, TactileSource, Tracker, TrackerConfig, TrackerFrame,
};

fn sequence(shape: Shape, seed: u64) -> Sequence {
    let mut c = SequenceConfig::new(shape, seed);
    c.render.width = 8;
    c.render.height = 8;
    simulate_sequence(&c)
}

fn oracle(seq: &Sequence) -> OracleTactile {
    oracle_of(seq, &frames(seq))
}

/// Exact tactile measurements for the tracker steps of `frames` (tracker step t is frame
/// `frames[t].0`).
fn oracle_of(seq: &Sequence, frames: &[(usize, TrackerFrame)]) -> OracleTactile {
    OracleTactile {
        sensor_in_object: frames
            .iter()
            .map(|(k, _)| seq.frames[*k].object.between(&seq.frames[*k].sensor))
            .collect(),
        sigma: None,
        gel_contact: Vec::new(),
    }
}

/// Tracks `frames` (index, frame) of `seq`; returns the smoothed RMSE in mm and the number of
/// rejected sensor measurements.
fn track(
    seq: &Sequence,
    frames: &[(usize, TrackerFrame)],
    source: &mut dyn TactileSource,
) -> (f64, usize) {
    let shape = seq.config.shape;
    let cfg = TrackerConfig::new(shape.limit_surface_ratio());
    let mut tracker = Tracker::new(cfg, Arc::new(shape), seq.frames[0].object).unwrap();
    let mut rejected = 0;
    for (k, f) in frames {
        let r = tracker.step(f, source).unwrap();
        if r.rejected_sensor && std::env::var("DBG").is_ok() {
            let p = seq.frames[k.saturating_sub(1)].sensor_measured;
            eprintln!("rejected {k} t={} {:?} prev {:?}", f.time, f.sensor, p);
        }
        rejected += r.rejected_sensor as usize;
    }
    let truth: Vec<Pose2> = frames.iter().map(|(k, _)| seq.frames[*k].object).collect();
    let e = trajectory_error(&tracker.trajectory(), &truth);
    (e.trans_euclidean * 1e3, rejected)
}

fn frames(seq: &Sequence) -> Vec<(usize, TrackerFrame)> {
    seq.frames
        .iter()
        .enumerate()
        .map(|(k, f)| {
            (
                k,
                TrackerFrame {
                    sensor: f.sensor_measured,
                    contact: f.contact,
                    time: f.time,
                    new_episode: false,
                },
            )
        })
        .collect()
}

/// The first step in contact after `from`.
fn contact_step(seq: &Sequence, from: usize) -> usize {
    (from..seq.frames.len())
        .find(|&k| seq.frames[k].contact)
        .expect("the sequence touches the object")
}

#[test]
fn a_ten_metre_glitch_is_rejected_and_does_not_poison_the_track() {
    for (i, shape) in [Shape::PAPER_DISC, Shape::PAPER_RECT, Shape::PAPER_ELLIP]
        .into_iter()
        .enumerate()
    {
        let seq = sequence(shape, 900 + i as u64);
        let clean = frames(&seq);
        let mut glitched = clean.clone();
        let k = contact_step(&seq, 100) + 20;
        glitched[k].1.sensor.x += 10.0;
        for source in [
            &mut NoTactile as &mut dyn TactileSource,
            &mut oracle(&seq) as &mut dyn TactileSource,
        ] {
            let (base, rejected_clean) = track(&seq, &clean, source);
            let (with_glitch, rejected) = track(&seq, &glitched, source);
            assert_eq!(
                rejected_clean, 0,
                "{shape:?}: a clean measurement was rejected"
            );
            assert_eq!(rejected, 1, "{shape:?}: the glitch was not rejected");
            assert!(
                with_glitch <= 1.1 * base + 0.05,
                "{shape:?}: {with_glitch:.3} mm with the glitch vs {base:.3} mm without"
            );
        }
    }
}

#[test]
fn a_real_jump_is_followed_after_the_recovery_frames() {
    let seq = sequence(Shape::PAPER_DISC, 7);
    let shape = seq.config.shape;
    let cfg = TrackerConfig::new(shape.limit_surface_ratio());
    let mut tracker = Tracker::new(cfg, Arc::new(shape), seq.frames[0].object).unwrap();
    // Out of contact, the sensor is re-homed 0.5 m away and stays there.
    let mut rejected = Vec::new();
    for k in 0..30 {
        let mut sensor = seq.frames[k].sensor_measured;
        if k >= 10 {
            sensor.x += 0.5;
        }
        let frame = TrackerFrame {
            sensor,
            contact: false,
            time: seq.frames[k].time,
            new_episode: false,
        };
        rejected.push(
            tracker
                .step(&frame, &mut NoTactile)
                .unwrap()
                .rejected_sensor,
        );
    }
    let n = rejected.iter().filter(|&&r| r).count();
    assert_eq!(n, 4, "{rejected:?}");
    assert!(!rejected[29]);
    let e = tracker
        .solver()
        .estimate(touchtrack_track::sensor_key(29))
        .and_then(|v| v.as_pose2().copied())
        .unwrap();
    assert!((e.x - (seq.frames[29].sensor_measured.x + 0.5)).abs() < 1e-3);
}

#[test]
fn nan_and_time_going_backwards_are_errors_that_change_nothing() {
    let seq = sequence(Shape::PAPER_RECT, 11);
    let all = frames(&seq);
    let shape = seq.config.shape;
    let cfg = TrackerConfig::new(shape.limit_surface_ratio());
    let mut tracker = Tracker::new(cfg, Arc::new(shape), seq.frames[0].object).unwrap();
    for (_, f) in &all[..50] {
        tracker.step(f, &mut NoTactile).unwrap();
    }
    let before = tracker.trajectory();
    let mut nan = all[50].1;
    nan.sensor.y = f64::NAN;
    let e = tracker.step(&nan, &mut NoTactile).unwrap_err().to_string();
    assert!(e.contains("non-finite"), "{e}");
    let mut inf_time = all[50].1;
    inf_time.time = f64::INFINITY;
    assert!(tracker.step(&inf_time, &mut NoTactile).is_err());
    let e = tracker
        .step(&all[49].1, &mut NoTactile)
        .unwrap_err()
        .to_string();
    assert!(e.contains("not after the previous frame"), "{e}");
    let e = tracker
        .step(&all[10].1, &mut NoTactile)
        .unwrap_err()
        .to_string();
    assert!(e.contains("time order"), "{e}");
    assert_eq!(tracker.steps(), 50);
    assert_eq!(tracker.trajectory(), before);
    // And it carries on.
    tracker.step(&all[50].1, &mut NoTactile).unwrap();
    assert_eq!(tracker.steps(), 51);
}

#[test]
fn dropped_frames_and_time_gaps_track_on() {
    let seq = sequence(Shape::PAPER_ELLIP, 13);
    let all = frames(&seq);
    let k = contact_step(&seq, 100) + 10;
    // Three frames lost in contact, and one half-second pause while out of contact (which
    // shifts every later timestamp but nothing else).
    let mut gappy: Vec<(usize, TrackerFrame)> = all
        .iter()
        .filter(|(i, _)| !(k..k + 3).contains(i))
        .copied()
        .collect();
    for (_, f) in gappy.iter_mut().skip(5) {
        f.time += 0.5;
    }
    let (base, _) = track(&seq, &all, &mut oracle(&seq));
    let (gaps, rejected) = track(&seq, &gappy, &mut oracle_of(&seq, &gappy));
    assert_eq!(rejected, 0);
    assert!(
        gaps < 2.0 * base + 0.5,
        "{gaps:.3} mm with gaps vs {base:.3} mm"
    );
}

#[test]
fn fixed_lag_tracks_long_streams_close_to_full_smoothing() {
    let mut c = SequenceConfig::new(Shape::PAPER_DISC, 21);
    c.steps = 900;
    c.render.width = 8;
    c.render.height = 8;
    let seq = simulate_sequence(&c);
    let all = frames(&seq);
    let shape = seq.config.shape;
    let run = |lag: Option<usize>| {
        let mut cfg = TrackerConfig::new(shape.limit_surface_ratio());
        cfg.fixed_lag_steps = lag;
        let mut tracker = Tracker::new(cfg, Arc::new(shape), seq.frames[0].object).unwrap();
        let mut source = oracle(&seq);
        for (k, f) in &all {
            tracker
                .step(f, &mut source)
                .unwrap_or_else(|e| panic!("lag {lag:?}, step {k}: {e}"));
        }
        assert_eq!(tracker.trajectory().len(), all.len());
        let truth: Vec<Pose2> = seq.frames.iter().map(|f| f.object).collect();
        (
            trajectory_error(&tracker.trajectory(), &truth).trans_euclidean * 1e3,
            tracker.solver().num_variables(),
        )
    };
    let (full, full_vars) = run(None);
    let (lagged, lag_vars) = run(Some(100));
    assert_eq!(full_vars, 2 * all.len());
    assert!(
        lag_vars <= 2 * 101,
        "{lag_vars} variables held with a 100-step lag"
    );
    assert!(
        lagged < 1.5 * full + 0.5,
        "fixed lag {lagged:.3} mm vs full {full:.3} mm"
    );
}
