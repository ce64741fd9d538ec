//! Prints per-step solver work for one simulated sequence (oracle tactile): a profiling aid.
use std::sync::Arc;
use touchtrack_geometry::Shape;
use touchtrack_sim::{simulate_sequence, SequenceConfig};
use touchtrack_track::{OracleTactile, Tracker, TrackerConfig, TrackerFrame};

fn main() {
    let seed: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(3);
    let mut c = SequenceConfig::new(Shape::PAPER_RECT, seed);
    c.render.width = 8;
    c.render.height = 8;
    let seq = simulate_sequence(&c);
    let cfg = TrackerConfig::new(seq.config.shape.limit_surface_ratio());
    let mut tracker = Tracker::new(cfg, Arc::new(seq.config.shape), seq.frames[0].object).unwrap();
    let mut src = OracleTactile {
        sensor_in_object: seq
            .frames
            .iter()
            .map(|f| f.object.between(&f.sensor))
            .collect(),
    };
    for (t, f) in seq.frames.iter().enumerate() {
        let r = tracker
            .step(
                &TrackerFrame {
                    sensor: f.sensor_measured,
                    contact: f.contact,
                    time: f.time,
                },
                &mut src,
            )
            .unwrap();
        if t % 10 == 0 || r.seconds > 2e-3 {
            println!(
                "t {t:3} contact {} ms {:.3} factors {} relin {} reelim {}",
                f.contact as u8,
                r.seconds * 1e3,
                r.factors,
                r.relinearized,
                r.reeliminated
            );
        }
    }
}
