//! The metrics of a run as `metrics.json` stores them.

use super::*;
use std::collections::BTreeMap;
use touchtrack_data::TrackerParams;
use touchtrack_learn::calibration::Calibration;
use touchtrack_track::eval::FrameFigures;
use touchtrack_track::eval::{summarize, ClassSource, SequenceRun};

/// What the metrics mean, for the JSON and the report.
pub const METRICS_DOC: &str = "Final-step values over sequences (median, IQR). rmse_trans_mm: smoothed Euclidean translation RMSE over the whole trajectory as held after the last step (mm); rmse_trans_axis_mm: the paper's per-axis figure sqrt(mean of dx² and dy² pooled) (mm, √2 smaller for isotropic errors); rmse_rot_deg: smoothed wrapped rotation RMSE (deg); causal_*: RMSE over the sequence of the pose of step t as estimated at step t; runtime_ms: wall time of the solver's part of each step only — the iSAM2 update, reading the current estimate, the fixed lag's window slid, and the tactile consistency check's physics-only step — measured while the modes run in parallel; not perception, the network or factor construction: frame_ms_* is the whole frame (frame_timing_doc). The error-over-time curve of a sequence longer than 2000 steps is scored about 2000 times, held in between; final values are exact.";

/// One scored recording: its id, and the episodes it was composed of.
#[derive(Clone, Debug, serde::Serialize)]
#[serde(untagged)]
pub enum ScoredRecording {
    /// A recording tracked as it is.
    Recorded(String),
    /// A sequence composed of episodes.
    Composed {
        /// Its id.
        id: String,
        /// Its episodes.
        parts: Vec<String>,
    },
}

/// What `eval` and `track` report: the run's settings and the typed summary.
#[derive(Clone, Debug, serde::Serialize)]
pub struct EvalMetrics {
    /// The dataset.
    pub data: String,
    /// The tactile model, if any.
    pub model: Option<String>,
    /// The split scored.
    pub split: &'static str,
    /// The split rule.
    pub split_rule: String,
    /// The dataset's layout.
    pub layout: touchtrack_data::Layout,
    /// The tracking protocol.
    pub protocol: String,
    /// Whether seen data was allowed.
    pub overlap_allowed: bool,
    /// The recordings scored.
    pub recordings: Vec<ScoredRecording>,
    /// The tactile factor variant.
    pub tactile_factor: String,
    /// Where its σ came from.
    pub tactile_sigma: String,
    /// The σ scale.
    pub sigma_scale: f64,
    /// The fixed lag, if any.
    pub fixed_lag_steps: Option<usize>,
    /// Sequences scored.
    pub sequences: usize,
    /// What the figures mean.
    pub metrics: &'static str,
    /// The figures.
    #[serde(flatten)]
    pub summary: touchtrack_track::eval::EvalSummary,
    /// Calibration of the tactile model's σ on the scored recordings' pairs, per shape.
    pub tactile_calibration: BTreeMap<String, Calibration>,
    /// Where the data came from, as its manifest says (generator, seed, world …).
    pub data_provenance: serde_json::Map<String, serde_json::Value>,
    /// What looked wrong but did not stop the run.
    pub warnings: Vec<String>,
    /// Recordings scored.
    pub n_scored: usize,
    /// Recordings that could not be tracked (each in `failed`, left out of the figures).
    pub n_failed: usize,
    /// The gel pusher's contact physics.
    pub physics: GelPhysics,
    /// The sliding contact's μ per shape (empty with sticking physics).
    pub friction: BTreeMap<String, f64>,
    /// The splits μ was fitted on (`train`, `validation`; empty when `--friction` gave it
    /// or the contact sticks).
    pub friction_fitted_on: Vec<&'static str>,
    /// Shapes whose μ was not fitted (their recordings had no push that tells μ) but fell
    /// back to the default (named in `warnings` too).
    pub friction_defaulted: Vec<String>,
    /// Where each frame's contact class came from (`image`: what a robot has; `labels`: the
    /// recordings' ground truth).
    pub class_source: ClassSource,
    /// Inferred class and detected contact against the recordings' labels and contact, per
    /// shape: the labels score perception here, they decide nothing with `class_source`
    /// `image`.
    pub perception_check: BTreeMap<String, PerceptionCheck>,
    /// The robust loss on the pushing, SDF and tactile factors.
    pub robust: String,
    /// Whether gel-contact readings were allowed into the graph (`--gel-contact`): the oracle's
    /// always, learnt mode's where the model has a readout (`gel_contact` in its config).
    pub gel_contact: bool,
    /// Whether the sliding gel pushed on an episode's first step of contact
    /// (`--first-contact-push`; `false`: the at-rest link there).
    pub first_contact_push: bool,
    /// Those recordings, with their error.
    pub failed: Vec<FailedRecording>,
    /// The file θ came from (`--params`) and θ (`null`: the defaults).
    pub params_file: Option<String>,
    /// θ per shape (`"*"`: any other shape).
    pub params: Option<BTreeMap<String, TrackerParams>>,
    /// The learnt mode's per-frame wall time over every recording timed (`frame_ms_*`,
    /// `update_ms_contact_*`, `stages_ms_contact`: see [`FRAME_TIMING_DOC`]).
    #[serde(flatten)]
    pub frame_timing: Option<FrameFigures>,
    /// The same per shape.
    pub frame_timing_by_shape: BTreeMap<String, FrameFigures>,
    /// What the per-frame figures cover (absent without them).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame_timing_doc: Option<&'static str>,
}

/// What the per-frame figures measure.
pub const FRAME_TIMING_DOC: &str = "Per-frame wall time of the learnt mode, from TouchTracker::step being called with a decoded image to the pose returned: contact detection, features, the transform network on the step's pairs and the factors (stage 'factors', with gating), the tactile consistency check ('shadow'), the iSAM2 update, the estimate and marginal ('finish'). Each timed recording is tracked once more after the modes, alone, on one thread (rayon and the network confined to it); the class is not given (the shape's is used, as online). ms; stages_ms_contact holds [median, p99] over contact frames.";

impl EvalMetrics {
    /// As JSON, keys sorted (the files' and `--json`'s form).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or(serde_json::Value::Null)
    }
}

/// The splits the sliding contact's μ was fitted on under `opts` ([`FrictionFit`]).
fn friction_fitted_on(opts: &RunOptions) -> Vec<&'static str> {
    match (opts.physics, opts.friction) {
        (GelPhysics::Sliding, None) => opts.friction_fit.splits(opts.split).to_vec(),
        _ => Vec::new(),
    }
}

/// The metrics of `runs` with the settings they ran under.
pub fn metrics_json(runs: &[SequenceRun], selection: &Selection, opts: &RunOptions) -> EvalMetrics {
    let recordings = selection
        .recordings
        .iter()
        .map(|r| {
            if r.parts.is_empty() {
                ScoredRecording::Recorded(r.id.clone())
            } else {
                ScoredRecording::Composed {
                    id: r.id.clone(),
                    parts: r.parts.clone(),
                }
            }
        })
        .collect();
    let (data, model) = match &opts.final_paths {
        Some(f) => (f.data.clone(), f.model.clone()),
        None => (opts.data.clone(), opts.model.clone()),
    };
    EvalMetrics {
        data: data.display().to_string(),
        model: model.as_ref().map(|m| m.display().to_string()),
        data_provenance: data_provenance(&opts.data),
        warnings: selection.warnings.clone(),
        n_scored: selection.recordings.len(),
        n_failed: selection.failed.len(),
        physics: opts.physics,
        friction: selection.friction.clone(),
        friction_fitted_on: friction_fitted_on(opts),
        friction_defaulted: selection.friction_defaulted.clone(),
        class_source: opts.class_source.into(),
        perception_check: selection.perception.clone(),
        robust: opts.robust.loss().name().to_string(),
        gel_contact: opts.gel_contact,
        first_contact_push: opts.first_contact_push,
        failed: selection.failed.clone(),
        params_file: opts
            .final_paths
            .as_ref()
            .and_then(|f| f.params.as_ref())
            .or(opts.params.as_ref())
            .map(|p| p.display().to_string()),
        params: selection.params.clone(),
        split: opts.split.name(),
        split_rule: opts.dataset.split_rule.clone(),
        layout: selection.layout,
        protocol: format!("{:?}", selection.protocol).to_lowercase(),
        overlap_allowed: opts.allow_overlap,
        recordings,
        tactile_factor: format!("{:?}", opts.tactile).to_lowercase(),
        tactile_sigma: format!("{:?}", opts.tactile_sigma).to_lowercase(),
        sigma_scale: opts.sigma_scale,
        fixed_lag_steps: opts.effective_fixed_lag(),
        sequences: selection.recordings.len(),
        metrics: METRICS_DOC,
        summary: summarize(runs),
        tactile_calibration: selection.calibration.clone(),
        frame_timing: selection.frame_timing.as_ref().map(|(all, _)| all.clone()),
        frame_timing_by_shape: selection
            .frame_timing
            .as_ref()
            .map(|(_, s)| s.clone())
            .unwrap_or_default(),
        frame_timing_doc: selection.frame_timing.as_ref().map(|_| FRAME_TIMING_DOC),
    }
}
