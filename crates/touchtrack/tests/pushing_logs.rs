//! Pushing logs end to end: a simulated push by a round probe, written as MIT Push JSON and as
//! our log, read back and tracked against its motion capture.

mod common;

use touchtrack_data::{read_push_log, write_push_log, PushLogFormat};
use touchtrack_geometry::{ObjectOutline, OutlineBase, Polygon, Vector2};
use touchtrack_sim::{simulate_push, PushSpec};
use touchtrack_track::pushlog::{track_log, LogMethod, LogTrackOptions};

fn square_block() -> ObjectOutline {
    let h = 0.0495;
    let v = [(-h, -h), (h, -h), (h, h), (-h, h)].map(|(x, y)| Vector2::new(x, y));
    ObjectOutline::sharp(OutlineBase::Polygon(Polygon::new(&v).unwrap()))
}

#[test]
fn explore() {
    let mut spec = PushSpec::mit_push_like(square_block(), 0.00475);
    spec.level = std::env::var("LEVEL").ok().and_then(|s| s.parse().ok()).unwrap_or(0.5);
    let dir = common::temp_dir("pushing-logs", "explore");
    for seed in 100..112 {
        let sim = simulate_push(&spec, seed);
        let path = dir.join(format!("p{seed}.json"));
        write_push_log(&path, &sim.log, PushLogFormat::MitPush).unwrap();
        let log = read_push_log(&path).unwrap();
        let mut opts = LogTrackOptions::new(square_block(), 0.00475);
        if let Ok(m) = std::env::var("MODEL") {
            opts.contact_model = if m == "f" { touchtrack_track::ContactModel::Frictionless } else { touchtrack_track::ContactModel::Measured };
        }
        opts.force_direction_sigma = std::env::var("FDS").ok().and_then(|s| s.parse().ok());
        let run = track_log(&log, &opts).unwrap();
        let rot = touchtrack_sim::push::total_rotation(&sim.truth).to_degrees();
        let travel = touchtrack_sim::push::travel(&sim.truth);
        print!("seed {seed} rot {rot:.1} travel {travel:.3} mu {:.2} steps {} ms {:.3} | ", sim.world.probe_mu, run.contact.len(), run.median_update_ms);
        for (m, x) in LogMethod::ALL.iter().zip(&run.metrics) {
            print!("{} {:.1}mm/{:.1}° fin {:.1}/{:.1}  ", m.name(), x.trans_rmse_mm, x.rot_rmse_deg, x.final_trans_mm, x.final_rot_deg);
        }
        println!();
    }
}
