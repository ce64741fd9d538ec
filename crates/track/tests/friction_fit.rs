//! The sliding contact's μ fitted with the tracker in the loop, given the true rotations: the
//! fit follows the friction the pushes slid at.

use touchtrack_data::{read_seq, Recording, Split};
use touchtrack_geometry::Shape;
use touchtrack_sim::record::write_sequence;
use touchtrack_sim::{simulate_sequence, SequenceConfig};
use touchtrack_track::friction::{
    pick_tracking_friction, rotation_conditioned_error, TRACKING_GRID,
};

/// The fitted μ of two rectangle sequences simulated (ideal world) at friction `mu`.
fn fit_at(mu: f64, dir: &std::path::Path) -> f64 {
    let mut recordings = Vec::new();
    for i in 0..2 {
        let mut c = SequenceConfig::new(Shape::PAPER_RECT, 70 + i as u64);
        c.render.width = 8;
        c.render.height = 8;
        c.mu_range = (mu, mu);
        let root = dir.join(format!("rect-{mu}"));
        let path = write_sequence(&root, i, &simulate_sequence(&c)).unwrap();
        let s = read_seq(&path).unwrap();
        recordings.push(Recording::from_seq(
            &s,
            format!("rect/{i}"),
            Split::Train,
            None,
        ));
    }
    let errors: Vec<Vec<f64>> = TRACKING_GRID
        .iter()
        .map(|&m| {
            recordings
                .iter()
                .map(|r| rotation_conditioned_error(r, m).unwrap())
                .collect()
        })
        .collect();
    pick_tracking_friction(&errors).unwrap()
}

#[test]
fn the_tracking_fit_follows_the_friction_the_pushes_slid_at() {
    let dir = tempfile::Builder::new()
        .prefix("touchtrack-friction-")
        .tempdir()
        .unwrap();
    // The fit is an effective μ, on a grid that starts at 0.2: low for slippery pushes, high
    // for grippy ones (with the contact where the gel really touches, pushes at 1.0 track
    // alike from 0.65 up, and the fit takes the lowest of them).
    let (slippery, grippy) = (fit_at(0.1, dir.path()), fit_at(1.0, dir.path()));
    assert!(slippery <= 0.3, "μ 0.1 fitted as {slippery}");
    assert!(grippy >= 0.6, "μ 1.0 fitted as {grippy}");
    assert_eq!(pick_tracking_friction(&[]), None);
    // Pushes that never slid tell no μ apart.
    let alike = vec![vec![0.002, 0.003]; TRACKING_GRID.len()];
    assert_eq!(pick_tracking_friction(&alike), None);
}
