//! The pusher–object friction μ of the sliding contact, fitted on recordings with ground
//! truth (a training split): the μ whose motion-cone prediction of each step's object motion
//! is closest, in least squares, to the recorded motion. Only poses are used, so real
//! recordings in the paper's layout fit as well as simulated ones.

use crate::factors::SignedDistance;
use crate::probe::motion_cone_in_contact;
use touchtrack_data::Recording;
use touchtrack_geometry::{wrap_angle, Vector2, Vector3};

/// The μ grid of the fit: 0 to 1.5 in steps of 0.05.
const GRID: std::ops::RangeInclusive<u32> = 0..=30;
const GRID_STEP: f64 = 0.05;

/// One pushing step in the frame of the object after it: contact point, inward normal,
/// pusher displacement, object displacement.
#[derive(Clone, Copy, Debug)]
pub struct PushStep {
    contact: Vector2,
    normal: Vector2,
    pusher: Vector2,
    object: Vector3,
}

/// The pushing steps of `rec` (both frames in one contact episode) with their geometry from
/// `sdf`, at the recording's true object and sensor poses.
pub fn push_steps(rec: &Recording, sdf: &dyn SignedDistance) -> Vec<PushStep> {
    let mut out = Vec::new();
    for t in 1..rec.len() {
        let same_episode = rec.episode.get(t) == rec.episode.get(t - 1)
            && rec.episode.get(t).is_some_and(|e| e.is_some());
        if !(rec.contact[t] && rec.contact[t - 1] && same_episode) {
            continue;
        }
        let (a, b) = (rec.object[t - 1], rec.object[t]);
        let (e0, e1) = (rec.sensor[t - 1], rec.sensor[t]);
        let rbt = b.rotation().transpose();
        let q = rbt * (e1.translation() - b.translation());
        let (d, g) = sdf.distance(&q);
        let v = rbt * (b.translation() - a.translation());
        out.push(PushStep {
            contact: q - g * d,
            normal: -g,
            pusher: rbt * (e1.translation() - e0.translation()),
            object: Vector3::new(v[0], v[1], wrap_angle(b.theta - a.theta)),
        });
    }
    out
}

/// Squared prediction error of `steps` at friction `mu` (rotation weighed by `c`).
fn cost(steps: &[PushStep], c2: f64, mu: f64) -> f64 {
    let c = c2.sqrt();
    steps
        .iter()
        .map(|s| {
            let p = motion_cone_in_contact(&s.contact, &s.normal, &s.pusher, c2, mu);
            let d = s.object - p;
            d[0] * d[0] + d[1] * d[1] + (c * d[2]).powi(2)
        })
        .sum()
}

/// The μ on the grid (0–1.5, step 0.05) that predicts `steps` best for an object of
/// limit-surface ratio² `c2`; `None` without steps.
pub fn fit_friction(steps: &[PushStep], c2: f64) -> Option<f64> {
    if steps.is_empty() || !(c2.is_finite() && c2 > 0.0) {
        return None;
    }
    GRID.map(|k| k as f64 * GRID_STEP)
        .map(|mu| (mu, cost(steps, c2, mu)))
        .filter(|(_, c)| c.is_finite())
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(mu, _)| mu)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fit_recovers_the_friction_that_made_the_motion() {
        let c2 = 0.03f64.powi(2);
        let n = Vector2::new(1.0, 0.0);
        let mut steps = Vec::new();
        for k in 0..40 {
            // Oblique pushes at several contact points: some stick, some slide at μ 0.35.
            let y = -0.04 + 0.002 * k as f64;
            let angle = -0.8 + 0.04 * k as f64;
            let pusher = Vector2::new(angle.cos(), angle.sin()) * 1e-3;
            let contact = Vector2::new(-0.05, y);
            steps.push(PushStep {
                contact,
                normal: n,
                pusher,
                object: crate::probe::motion_cone_twist(&contact, &n, &pusher, c2, 0.35),
            });
        }
        let mu = fit_friction(&steps, c2).unwrap_or(f64::NAN);
        assert!((mu - 0.35).abs() < 1e-9, "{mu}");
        assert_eq!(fit_friction(&[], c2), None);
    }
}
