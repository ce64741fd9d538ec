//! `track`'s per-recording estimate file and its `summary.json`: typed, so their fields are
//! documented in one place.

use serde::Serialize;
use touchtrack_track::eval::{shape_name, SequenceRun};
use touchtrack_track::TrajectoryError;

/// One recording tracked in one mode, every step.
#[derive(Serialize)]
pub struct EstimateFile<'a> {
    /// The sequence's name.
    pub sequence: &'a str,
    /// Its id in the dataset.
    pub id: &'a str,
    /// The object's shape.
    pub shape: &'static str,
    /// The mode.
    pub mode: &'static str,
    /// Errors of the smoothed trajectory after the last step.
    #[serde(rename = "final")]
    pub final_smoothed: TrajectoryError,
    /// Errors of the causal (online) estimates.
    pub causal_rmse: TrajectoryError,
    /// Every step.
    pub steps: Vec<EstimateStep>,
}

/// One step of an [`EstimateFile`]; poses are `[x, y, θ]`.
#[derive(Serialize)]
pub struct EstimateStep {
    /// Step index.
    pub t: usize,
    /// Whether the image showed contact.
    pub contact_detected: bool,
    /// The smoothed estimate after the last step.
    pub estimate: [f64; 3],
    /// The estimate of this step as made at this step.
    pub causal: [f64; 3],
    /// The true object pose.
    pub truth: [f64; 3],
    /// The measured sensor pose.
    pub sensor_measured: [f64; 3],
    /// Wall time of this step's update (ms).
    pub update_ms: f64,
    /// The smoothed pose's marginal covariance, where known.
    pub smoothed_covariance: Option<[[f64; 3]; 3]>,
    /// Variables relinearised by this step's update.
    pub relinearized: usize,
    /// Variables re-eliminated by it.
    pub reeliminated: usize,
    /// Whether the tactile stream disagreed with the physics at this step (down-weighted).
    pub tactile_flagged: bool,
}

/// Where one recording's estimate is, for `summary.json`'s `estimates`.
#[derive(Serialize)]
pub struct EstimateIndex<'a> {
    /// The recording's id.
    pub id: &'a str,
    /// Its file under `--out`.
    pub file: &'a str,
}

fn pose(p: &touchtrack_geometry::Pose2) -> [f64; 3] {
    [p.x, p.y, p.theta]
}

impl<'a> EstimateFile<'a> {
    /// The file of run `r`.
    pub fn of(r: &'a SequenceRun) -> Self {
        let steps = (0..r.truth.len())
            .map(|t| EstimateStep {
                t,
                contact_detected: r.contact[t],
                estimate: pose(&r.estimate[t]),
                causal: pose(&r.causal[t]),
                truth: pose(&r.truth[t]),
                sensor_measured: pose(&r.sensor[t]),
                update_ms: r.update_ms[t],
                smoothed_covariance: r.smoothed_covariance.get(t).copied().flatten(),
                relinearized: r.solver_work[t][0],
                reeliminated: r.solver_work[t][1],
                tactile_flagged: r.tactile_flagged.get(t).copied().unwrap_or(false),
            })
            .collect();
        EstimateFile {
            sequence: &r.name,
            id: &r.id,
            shape: shape_name(r.shape),
            mode: r.mode.name(),
            final_smoothed: r.final_smoothed(),
            causal_rmse: r.causal_rmse(),
            steps,
        }
    }
}
