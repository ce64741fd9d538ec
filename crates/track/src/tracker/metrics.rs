//! Errors of an estimated trajectory against the truth.

use serde::{Deserialize, Serialize};
use touchtrack_geometry::Pose2;

/// Per-step errors of an estimate against the truth.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryError {
    /// RMSE of the Euclidean translation error (m).
    pub trans_euclidean: f64,
    /// The paper's per-axis translation RMSE, sqrt(mean of dx² and dy² pooled) (m).
    pub trans_per_axis: f64,
    /// RMSE of the wrapped rotation error (rad).
    pub rot: f64,
}

/// RMSE of `est` against `truth` over their common length.
pub fn trajectory_error(est: &[Pose2], truth: &[Pose2]) -> TrajectoryError {
    let n = est.len().min(truth.len());
    if n == 0 {
        return TrajectoryError::default();
    }
    let (mut st, mut sr) = (0.0, 0.0);
    for (e, t) in est.iter().zip(truth) {
        st += (e.x - t.x).powi(2) + (e.y - t.y).powi(2);
        sr += touchtrack_geometry::wrap_angle(e.theta - t.theta).powi(2);
    }
    let n = n as f64;
    TrajectoryError {
        trans_euclidean: (st / n).sqrt(),
        trans_per_axis: (st / (2.0 * n)).sqrt(),
        rot: (sr / n).sqrt(),
    }
}
