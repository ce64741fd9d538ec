//! Prints the slow steps of tracking one sequence from disk with oracle tactile factors:
//! `profile_steps SEQ.json [THRESHOLD_MS]` — a profiling aid.
use std::sync::Arc;
use touchtrack_data::read_seq;
use touchtrack_geometry::Pose2;
use touchtrack_track::{OracleTactile, Tracker, TrackerConfig, TrackerFrame};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let seq = read_seq(std::path::Path::new(&args[1]))?;
    let slow: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(2.0);
    let r = &seq.record;
    let p = |v: &[f64; 3]| Pose2::new(v[0], v[1], v[2]);
    let cfg = TrackerConfig::new(r.shape.limit_surface_ratio());
    let mut tracker = Tracker::new(cfg, Arc::new(r.shape), p(&r.obj_poses2d__world[0]))?;
    let mut src = OracleTactile {
        sensor_in_object: (0..r.len())
            .map(|t| p(&r.obj_poses2d__world[t]).between(&p(&r.ee_poses2d__world[t])))
            .collect(),
        sigma: None,
        gel_contact: Vec::new(),
    };
    let mut times = Vec::new();
    for t in 0..r.len() {
        let frame = TrackerFrame {
            sensor: p(&r.ee_poses2d__world_measured[t]),
            contact: r.contact_flag[t] == 1,
            time: t as f64 / r.rate_hz,
            new_episode: false,
        };
        let s = tracker.step(&frame, &mut src)?;
        times.push(s.seconds * 1e3);
        if s.seconds * 1e3 > slow {
            println!(
                "t {t:3} contact {} ms {:.3} factors {} relin {} reelim {}",
                frame.contact as u8,
                s.seconds * 1e3,
                s.factors,
                s.relinearized,
                s.reeliminated
            );
        }
    }
    println!(
        "median {:.3} ms, max {:.3} ms",
        touchtrack_track::stats::quantile(&times, 0.5),
        touchtrack_track::stats::quantile(&times, 1.0)
    );
    Ok(())
}
