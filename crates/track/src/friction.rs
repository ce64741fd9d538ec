//! The pusher–object friction μ of the sliding gel contact, fitted on recordings with ground
//! truth (a training split) with the tracker in the loop: each μ of a grid tracks the
//! recordings with their true relative rotations as tactile measurements, and the μ whose
//! tracks end closest to the truth wins. Only poses and contact flags are used, so real
//! recordings in the paper's layout fit as well as simulated ones.

#[cfg(feature = "learnt")]
use touchtrack_data::Recording;

/// A μ at which the motion cone all but never slides (only a push within 6° of the surface):
/// the sticking contact, as a candidate of the fit.
pub const STICKING_FRICTION: f64 = 10.0;

/// The μ candidates of the tracking fit (each tracks the recordings fitted on).
pub const TRACKING_GRID: [f64; 9] = [0.2, 0.3, 0.4, 0.5, 0.65, 0.8, 1.0, 1.5, STICKING_FRICTION];

/// The fit's loss over recordings' translation errors (m): their mean log (in mm, +0.1 so a
/// perfect track does not dominate).
fn mean_log_error(errors: &[f64]) -> f64 {
    errors.iter().map(|x| (x * 1e3 + 0.1).ln()).sum::<f64>() / errors.len().max(1) as f64
}

/// The smoothed translation RMSE (m) of `rec` tracked with the sliding gel contact at
/// friction `mu` and its true relative rotations as tactile measurements (the paper's
/// rotation-only σ), contact as recorded. The rotation known, what is left of the error is
/// the slide the contact model predicts wrongly — the μ to fit for fusion. (A one-step fit
/// of each step's motion to the motion cone also absorbed the limit surface's error, a real
/// pressure not being the nominal one, and chose too low a μ; with the physics alone μ barely
/// moves the track.)
#[cfg(feature = "learnt")]
pub fn rotation_conditioned_error(rec: &Recording, mu: f64) -> Result<f64, crate::TrackError> {
    use crate::eval::{run_sequence_tracker, Marginals, Mode, Perceived};
    let perceived = Perceived::as_recorded(rec);
    let (run, _) = run_sequence_tracker(
        rec,
        &perceived,
        Mode::Oracle,
        None,
        crate::TactileSigma::Paper,
        &|c, _| {
            c.gel_friction = Some(mu);
            c.full_tactile = false;
            // Exact rotations: two pairs a step say as much as thirty, at a tenth of the cost.
            c.tactile_k = (c.tactile_k.0, c.tactile_k.0 + 2);
            // True rotations need no check against the physics.
            c.consistency = None;
            // Nor the gel's absolute reading: with the rotation known, what is left of the
            // error is the slide, which is what tells μ (with the reading the fit stopped
            // following the friction the pushes slid at: tests/friction_fit.rs).
            c.gel_contact = false;
        },
        Marginals::Skip,
    )?;
    Ok(crate::trajectory_error(&run.estimate, &run.truth).trans_euclidean)
}

/// The μ of [`TRACKING_GRID`] with the least mean log translation error over `errors`
/// (`errors[k][i]`: recording i at grid point k); `None` without recordings or when every μ
/// tracks them alike (no push slid: nothing tells μ).
pub fn pick_tracking_friction(errors: &[Vec<f64>]) -> Option<f64> {
    let losses: Vec<(f64, f64)> = errors
        .iter()
        .zip(TRACKING_GRID)
        .filter(|(e, _)| !e.is_empty() && e.iter().all(|x| x.is_finite()))
        .map(|(e, mu)| (mu, mean_log_error(e)))
        .collect();
    let spread = losses.iter().map(|l| l.1).fold(f64::NEG_INFINITY, f64::max)
        - losses.iter().map(|l| l.1).fold(f64::INFINITY, f64::min);
    if spread.is_nan() || spread <= 1e-9 {
        return None;
    }
    losses
        .into_iter()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(mu, _)| mu)
}
