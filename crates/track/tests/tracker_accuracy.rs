//! The tracker on simulated sequences: oracle tactile measurements track closely, and tactile
//! factors help rotation over no-tactile.

use std::sync::Arc;
use touchtrack_geometry::{Pose2, Shape};
use touchtrack_sim::{simulate_sequence, Sequence, SequenceConfig};
use touchtrack_track::{
    trajectory_error, GelContact, NoTactile, OracleTactile, TactileSource, Tracker, TrackerConfig,
    TrackerFrame, TrajectoryError,
};

fn run(seq: &Sequence, source: &mut dyn TactileSource) -> (TrajectoryError, f64) {
    let (e, worst, _) = run_with_batch(seq, source);
    (e, worst)
}

/// Tracks `seq`; also returns the error of the batch reference on the same factors.
fn run_with_batch(
    seq: &Sequence,
    source: &mut dyn TactileSource,
) -> (TrajectoryError, f64, TrajectoryError) {
    let shape = seq.config.shape;
    let cfg = TrackerConfig::new(shape.limit_surface_ratio());
    let mut tracker = Tracker::new(cfg, Arc::new(shape), seq.frames[0].object).unwrap();
    let mut worst_ms: f64 = 0.0;
    for (k, f) in seq.frames.iter().enumerate() {
        let r = tracker
            .step(
                &TrackerFrame {
                    sensor: f.sensor_measured,
                    contact: f.contact,
                    time: f.time,
                    new_episode: false,
                },
                source,
            )
            .unwrap_or_else(|e| panic!("step {k}: {e}"));
        worst_ms = worst_ms.max(r.seconds * 1e3);
    }
    let truth: Vec<Pose2> = seq.frames.iter().map(|f| f.object).collect();
    let batch = tracker.batch_trajectory().unwrap();
    (
        trajectory_error(&tracker.trajectory(), &truth),
        worst_ms,
        trajectory_error(&batch, &truth),
    )
}

#[test]
fn oracle_tracks_closely_and_beats_no_tactile_in_rotation() {
    for (i, shape) in [Shape::PAPER_RECT, Shape::PAPER_DISC, Shape::PAPER_ELLIP]
        .into_iter()
        .enumerate()
    {
        let mut c = SequenceConfig::new(shape, 500 + i as u64);
        c.render.width = 8;
        c.render.height = 8;
        let seq = simulate_sequence(&c);
        let (oracle, worst_ms, batch) = run_with_batch(
            &seq,
            &mut OracleTactile {
                sensor_in_object: seq
                    .frames
                    .iter()
                    .map(|f| f.object.between(&f.sensor))
                    .collect(),
                sigma: None,
                gel_contact: Vec::new(),
            },
        );
        eprintln!("{shape:?}: slowest oracle update {worst_ms:.2} ms");
        // The incremental estimate is as good as the batch reference on the same factors.
        assert!(
            (oracle.trans_euclidean - batch.trans_euclidean).abs() < 1e-3
                && (oracle.rot - batch.rot).abs() < 0.2f64.to_radians(),
            "{shape:?}: incremental {oracle:?} vs batch {batch:?}"
        );
        let (none, _) = run(&seq, &mut NoTactile);
        eprintln!(
            "{shape:?}: oracle {:.2} mm {:.2}°, no-tactile {:.2} mm {:.2}°",
            oracle.trans_euclidean * 1e3,
            oracle.rot.to_degrees(),
            none.trans_euclidean * 1e3,
            none.rot.to_degrees()
        );
        // Smoothed RMSE over the whole sequence with exact tactile measurements.
        assert!(
            oracle.trans_euclidean < 0.015 && oracle.rot.to_degrees() < 5.0,
            "{shape:?}: oracle {oracle:?}"
        );
        if matches!(shape, Shape::Rect { .. }) {
            assert!(
                oracle.rot <= none.rot,
                "{shape:?}: oracle {oracle:?} vs no-tactile {none:?}"
            );
        }
    }
}

/// Tracks `seq` with the true relative poses: rotation only at the paper's σ, or the full
/// pose at a perfect measurement's floored σ.
fn oracle_run(seq: &Sequence, full: bool) -> TrajectoryError {
    let shape = seq.config.shape;
    let mut cfg = TrackerConfig::new(shape.limit_surface_ratio());
    cfg.full_tactile = full;
    let mut source = OracleTactile {
        sensor_in_object: seq
            .frames
            .iter()
            .map(|f| f.object.between(&f.sensor))
            .collect(),
        sigma: full.then_some([1e-4; 3]),
        gel_contact: Vec::new(),
    };
    let mut tracker = Tracker::new(cfg, Arc::new(shape), seq.frames[0].object).unwrap();
    for f in &seq.frames {
        let frame = TrackerFrame {
            sensor: f.sensor_measured,
            contact: f.contact,
            time: f.time,
            new_episode: false,
        };
        tracker.step(&frame, &mut source).unwrap();
    }
    let truth: Vec<Pose2> = seq.frames.iter().map(|f| f.object).collect();
    trajectory_error(&tracker.trajectory(), &truth)
}

#[test]
fn the_full_true_pose_tracks_a_sliding_contact_that_its_rotation_alone_does_not() {
    // In the realistic world the gel slides along the rectangle's faces; the sticking physics
    // denies the slide, the true relative pose's translation states it.
    let mut worst_full: f64 = 0.0;
    for seed in [600, 601, 602] {
        let mut c = SequenceConfig::new(Shape::PAPER_RECT, seed);
        c.render.width = 8;
        c.render.height = 8;
        c.world_level = 0.5;
        let seq = simulate_sequence(&c);
        let (full, rotation) = (oracle_run(&seq, true), oracle_run(&seq, false));
        eprintln!(
            "seed {seed}: full {:.2} mm, rotation only {:.2} mm",
            full.trans_euclidean * 1e3,
            rotation.trans_euclidean * 1e3
        );
        worst_full = worst_full.max(full.trans_euclidean);
        assert!(full.trans_euclidean <= rotation.trans_euclidean + 1e-3);
    }
    assert!(worst_full < 0.004, "full oracle {worst_full} m");
}

/// The gel-contact reading is absolute: with the truth's reading and no relative pairs at all,
/// a disc's position — which pushing physics alone places only up to its slide along the rim —
/// is tracked far closer, and the incremental estimate still equals the batch reference.
#[test]
fn the_gel_contact_reading_alone_places_a_disc() {
    let shape = Shape::PAPER_DISC;
    let mut c = SequenceConfig::new(shape, 611);
    c.render.width = 8;
    c.render.height = 8;
    let seq = simulate_sequence(&c);
    let gel_contact = seq
        .frames
        .iter()
        .map(|f| {
            let truth = GelContact::truth(&shape, &f.object.between(&f.sensor), 1e-3);
            truth.filter(|_| f.contact)
        })
        .collect();
    let mut readings = OracleTactile {
        sensor_in_object: Vec::new(),
        sigma: None,
        gel_contact,
    };
    let (gel, _, batch) = run_with_batch(&seq, &mut readings);
    let (none, _) = run(&seq, &mut NoTactile);
    eprintln!(
        "disc: gel-contact reading {:.2} mm, physics alone {:.2} mm",
        gel.trans_euclidean * 1e3,
        none.trans_euclidean * 1e3
    );
    assert!(
        gel.trans_euclidean < 0.5 * none.trans_euclidean,
        "gel {gel:?} vs no-tactile {none:?}"
    );
    assert!(
        (gel.trans_euclidean - batch.trans_euclidean).abs() < 1e-3,
        "incremental {gel:?} vs batch {batch:?}"
    );
}
