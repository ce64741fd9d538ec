//! `touchtrack track` and `touchtrack eval`: tracking modes on simulated sequences, metrics,
//! and the report.

use crate::commands::dataset::DataOptions;
use crate::commands::{progress_bar, report};
use anyhow::{bail, Context, Result};
use clap::builder::TypedValueParser as _;
use clap::{Args, ValueEnum};
use rayon::prelude::*;
use serde_json::json;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use touchtrack_data::{ComposeOptions, ContactSource, Recording};
use touchtrack_data::{TrackerParams, TrackerParamsFile};
use touchtrack_geometry::ShapeKind;
use touchtrack_learn::calibration::Calibration;
use touchtrack_learn::model::TactileModel;
use touchtrack_track::eval::{
    perceive, run_sequence, shape_name, summarize, ClassSource, Mode, SequenceRun, TactileSigma,
};
use touchtrack_track::eval::{FrameFigures, FrameTimes};
use touchtrack_track::tactile_calibration::calibration_by_shape;
use touchtrack_track::TrackerConfig;

/// Which recordings to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Split {
    /// The test split (used neither for training nor for calibration).
    Test,
    /// The validation split (a model calibrated on it is refused without --allow-overlap).
    Validation,
    /// The training split (refused with a model trained on it, without --allow-overlap).
    Train,
    /// Every recording (for a dataset simulated apart from the training data).
    All,
}

impl Split {
    fn name(&self) -> &'static str {
        match self {
            Split::Test => "test",
            Split::Validation => "validation",
            Split::Train => "train",
            Split::All => "all",
        }
    }

    fn admits(&self, s: touchtrack_data::Split) -> bool {
        match self {
            Split::Test => s == touchtrack_data::Split::Test,
            Split::Validation => s == touchtrack_data::Split::Validation,
            Split::Train => s == touchtrack_data::Split::Train,
            Split::All => true,
        }
    }
}

/// What is tracked.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Protocol {
    /// Each recording as recorded (seq layout: whole sequences with contact-free phases).
    Recorded,
    /// Each contact episode on its own.
    Episodes,
    /// The paper's test sequences: permutations of 3 episodes of one object, re-anchored, cut
    /// to --compose-steps (seeded by --seed).
    Composed,
}

/// The gel pusher's contact physics.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum GelPhysics {
    /// The contact point moves with the sensor (the paper's quasi-static factor).
    Sticking,
    /// Coulomb friction μ (`--friction`, or fitted on the train split): sticks inside the
    /// motion cone, slides along its edge outside.
    Sliding,
}

/// Tactile factor variant.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum TactileFactor {
    /// Rotation only (the paper's; with a β-NLL model, its learnt σ of θ).
    Rotation,
    /// Full SE(2) (with a β-NLL model, its learnt σ of `[tx, ty, θ]`; measured no better than
    /// rotation only on validation, see the README).
    Full,
}

/// Options shared by `track` and `eval`.
#[derive(Args, Debug, Clone)]
pub struct RunOptions {
    /// Dataset folder: ours (`<shape>/seq/seq_*.json`, from `touchtrack simulate`) or the
    /// paper's layout (detected).
    #[arg(long)]
    pub data: PathBuf,
    #[command(flatten)]
    pub dataset: DataOptions,
    /// What is tracked (default: recorded sequences on seq data, the paper's composed
    /// sequences on paper-layout data).
    #[arg(long, value_enum)]
    pub protocol: Option<Protocol>,
    /// Composed sequences: frames each (shorter permutations are skipped).
    #[arg(long, default_value_t = 450, value_parser = clap::value_parser!(u64).range(10..=1_000_000).map(|v| v as usize))]
    pub compose_steps: usize,
    /// Composed sequences: at most this many per object.
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(1..=100_000).map(|v| v as usize))]
    pub compose_sequences: usize,
    /// Seed of the composed sequences.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Report on recordings the model was trained or calibrated on (refused otherwise).
    #[arg(long)]
    pub allow_overlap: bool,
    /// Stated noise (std) of the measured sensor poses, `XY,THETA` (m, rad): the kinematic
    /// prior's σ. Default: what the data states (seq records, `object.json`), else the
    /// paper's 1e-5.
    #[arg(long, value_delimiter = ',', value_name = "XY,THETA")]
    pub sensor_noise: Option<Vec<f64>>,
    /// Tactile model folder (from `touchtrack train transform`); needed by `learnt` and `const`.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Fitted tracker weights θ (`tracker.json` from `touchtrack fit`; default: the built-in
    /// σ's and physics). Refused on recordings θ was fitted on, unless --allow-overlap.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Which sequences.
    #[arg(long, value_enum, default_value = "test")]
    pub split: Split,
    /// At most this many sequences per shape (0 = all).
    #[arg(long, default_value_t = 0)]
    pub max_sequences: usize,
    /// Tactile factor variant.
    #[arg(long, value_enum, default_value = "rotation")]
    pub tactile: TactileFactor,
    /// σ of the learnt and const tactile factors: the network's own per pair, the model's
    /// validation error, or the paper's.
    #[arg(long, value_enum, default_value = "auto")]
    pub tactile_sigma: SigmaChoice,
    /// With `--tactile-sigma model`: multiply the model's validation error by this. The ~30
    /// pairs of one step share its image, so their errors are correlated; the default √30
    /// makes them count as one measurement when fully correlated.
    #[arg(long, default_value_t = DEFAULT_SIGMA_SCALE)]
    pub sigma_scale: f64,
    /// Incremental solver: relinearise a variable when its update exceeds this.
    #[arg(long, default_value_t = 0.1)]
    pub relin_threshold: f64,
    /// Incremental solver: check for relinearisation every this many steps.
    #[arg(long, default_value_t = 1)]
    pub relin_skip: usize,
    /// Print one JSON object at the end.
    #[arg(long)]
    pub json: bool,
    /// Replace an existing output folder.
    #[arg(long)]
    pub force: bool,
    /// Fixed-lag smoothing over this many steps (more than 40, the tactile window), so cost
    /// and memory stay flat on endless streams; default 500 (a sequence shorter than 1000
    /// steps is smoothed whole).
    #[arg(long, value_parser = clap::value_parser!(u64).range(41..=1_000_000_000).map(|v| v as usize))]
    pub fixed_lag: Option<usize>,
    /// Smooth the whole stream, however long (the cost per step then grows with it).
    #[arg(long, conflicts_with = "fixed_lag")]
    pub full_smoothing: bool,
    /// The gel pusher's contact physics.
    #[arg(long, value_enum, default_value = "sticking")]
    pub physics: GelPhysics,
    /// Where each frame's contact class comes from: the image (the model's classifier, where
    /// validation chose one; the shape's default class otherwise) or the recording's labels
    /// (ground truth, for comparison).
    #[arg(long = "class", value_enum, default_value = "image")]
    pub class_source: ClassSourceName,
    /// Pusher–object friction μ of `--physics sliding` (default: fitted per shape on the
    /// dataset's train split, from its poses).
    #[arg(long, allow_negative_numbers = true)]
    pub friction: Option<f64>,
    /// Robust loss on the pushing, SDF and tactile factors.
    #[arg(long, value_enum, default_value = "none")]
    pub robust: crate::commands::pushlog::RobustChoice,
    /// Check the tactile stream against the physics alone and down-weight it while they
    /// disagree by more than this (degrees, median over 30 contact steps; 0: no check).
    #[arg(long, default_value_t = touchtrack_track::TactileConsistency::default().threshold.to_degrees())]
    pub tactile_check_deg: f64,
    /// σ multiplier of a tactile stream the check flags (`inf`: leave it out).
    #[arg(long, default_value_t = touchtrack_track::TactileConsistency::default().inflation)]
    pub tactile_check_inflation: f64,
    /// Where the data and model will be once the caller's output is in place (`demo` builds
    /// them in a staging folder): the paths the report names.
    #[arg(skip)]
    pub final_paths: Option<FinalPaths>,
    /// Leave out the per-frame timing pass (a caller that has it from another run).
    #[arg(skip)]
    pub skip_frame_timing: bool,
}

/// The paths a report names for its data and model, when they differ from where they are
/// read now.
#[derive(Clone, Debug, Default)]
pub struct FinalPaths {
    /// The dataset.
    pub data: PathBuf,
    /// The model.
    pub model: Option<PathBuf>,
    /// θ (`--params`).
    pub params: Option<PathBuf>,
}

impl RunOptions {
    /// Rejects option values the solver or the factors cannot use (as `solve` does).
    pub fn validate(&self) -> Result<()> {
        anyhow::ensure!(
            self.relin_threshold.is_finite() && self.relin_threshold >= 0.0,
            "--relin-threshold must be a finite number ≥ 0 (got {})",
            self.relin_threshold
        );
        anyhow::ensure!(
            self.relin_skip >= 1,
            "--relin-skip must be at least 1 (got {})",
            self.relin_skip
        );
        if let Some(n) = &self.sensor_noise {
            anyhow::ensure!(
                n.len() == 2 && n.iter().all(|v| v.is_finite() && *v > 0.0),
                "--sensor-noise takes two positive numbers XY,THETA (m, rad)"
            );
        }
        anyhow::ensure!(
            self.tactile_check_deg.is_finite()
                && (0.0..=180.0).contains(&self.tactile_check_deg)
                && self.tactile_check_inflation >= 1.0,
            "--tactile-check-deg must be in [0, 180] and --tactile-check-inflation ≥ 1 (inf: leave a flagged stream out)"
        );
        if let Some(mu) = self.friction {
            anyhow::ensure!(
                mu.is_finite() && (0.0..=10.0).contains(&mu),
                "--friction {mu}: expected μ in [0, 10]"
            );
        }
        anyhow::ensure!(
            self.sigma_scale.is_finite() && self.sigma_scale > 0.0,
            "--sigma-scale must be a positive number (got {})",
            self.sigma_scale
        );
        Ok(())
    }

    /// The tracker's fixed lag: `--fixed-lag`, none with `--full-smoothing`, the default
    /// otherwise.
    pub fn effective_fixed_lag(&self) -> Option<usize> {
        (!self.full_smoothing).then(|| {
            self.fixed_lag
                .unwrap_or(touchtrack_track::DEFAULT_FIXED_LAG)
        })
    }

    /// Checks `out` against the inputs and `--force`, before any work.
    pub fn prepare_output(&self, out: &Path) -> Result<touchtrack_io::Overwrite> {
        let mut inputs = vec![self.data.as_path()];
        if let Some(m) = &self.model {
            inputs.push(m.as_path());
        }
        crate::commands::prepare_output(out, self.force, &inputs)
    }
}

pub use touchtrack_track::DEFAULT_SIGMA_SCALE;
use touchtrack_track::DEFAULT_TACTILE_WINDOW;

/// Tactile σ choice.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SigmaChoice {
    /// `learned` when the model has an uncertainty head, `model` otherwise.
    Auto,
    /// The network's σ per pair (uncertainty head, validation temperature), inflated for the
    /// validated correlation of the pairs of one step.
    Learned,
    /// The model's RMS error on its validation pairs.
    Model,
    /// The paper's [1, 1, 1e-5].
    Paper,
}

/// Arguments of `touchtrack track`.
#[derive(Args, Debug)]
pub struct TrackArgs {
    #[command(flatten)]
    pub run: RunOptions,
    /// Mode.
    #[arg(long, value_enum, default_value = "learnt")]
    pub mode: ModeName,
    /// Output folder: one estimate JSON per sequence and `summary.json`.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write each sequence as `<name>.mcap` beside its JSON (ROS 2 messages for Foxglove
    /// or Rerun: smoothed pose with covariance, causal pose, truth, sensor, contact, tactile
    /// images).
    #[arg(long)]
    pub mcap: bool,
}

/// Arguments of `touchtrack eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    #[command(flatten)]
    pub run: RunOptions,
    /// Modes, comma-separated (default: all four; without --model, no-tactile and oracle).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub modes: Vec<ModeName>,
    /// Report folder: `report.html` (self-contained), plots, `metrics.json`.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write `mcap/<name>.mcap` per recording: every mode's smoothed (with covariance) and
    /// causal estimate (`/touchtrack/MODE/…`), truth, sensor, contact, tactile images.
    #[arg(long)]
    pub mcap: bool,
}

/// The recordings a run tracks and what they are.
pub struct Selection {
    /// The recordings, per shape in file order.
    pub recordings: Vec<Recording>,
    /// The dataset's layout.
    pub layout: touchtrack_data::Layout,
    /// The protocol used.
    pub protocol: Protocol,
    /// The tactile model's σ calibration on these recordings' pairs, per shape (filled by
    /// [`run_modes`] when the learnt mode ran).
    pub calibration: BTreeMap<String, Calibration>,
    /// What looked wrong but did not stop the run (a model used outside its training data).
    pub warnings: Vec<String>,
    /// Recordings that could not be tracked, left out of the figures.
    pub failed: Vec<FailedRecording>,
    /// The sliding contact's μ per shape (empty with sticking physics).
    pub friction: BTreeMap<String, f64>,
    /// θ from `--params`, per shape name (`"*"`: any other shape; `None`: the defaults).
    pub params: Option<BTreeMap<String, TrackerParams>>,
    /// The learnt mode's per-frame wall time, all recordings timed and per shape (filled by
    /// [`run_modes`] when the learnt mode ran on recordings whose images decide contact).
    pub frame_timing: Option<(FrameFigures, BTreeMap<String, FrameFigures>)>,
    /// Inferred class and contact against the recordings', per shape (filled by
    /// [`run_modes`]).
    pub perception: BTreeMap<String, PerceptionCheck>,
}

/// The recordings of `opts.split` under `opts.protocol`, at most `opts.max_sequences` per
/// shape.
pub fn select_recordings(opts: &RunOptions) -> Result<Selection> {
    let ds = opts.dataset.open(&opts.data, opts.json)?;
    let protocol = opts.protocol.unwrap_or(match ds.layout {
        touchtrack_data::Layout::Seq => Protocol::Recorded,
        touchtrack_data::Layout::Paper => Protocol::Composed,
    });
    let chosen: Vec<&Recording> = ds
        .recordings
        .iter()
        .filter(|r| opts.split.admits(r.split))
        .collect();
    if chosen.is_empty() {
        bail!(
            "{}: no recordings in the {} split (split rule {}; a dataset needs at least {} \
             sequences per shape for every split to have one; or use --split all on a dataset \
             simulated apart from the training data)",
            opts.data.display(),
            opts.split.name(),
            ds.split_rule.label(),
            ds.split_rule.train + ds.split_rule.validation + ds.split_rule.test
        );
    }
    let recordings = match protocol {
        Protocol::Recorded => {
            if let Some(r) = chosen
                .iter()
                .find(|r| r.contact_source == ContactSource::Recorded)
            {
                bail!(
                    "{}: --protocol recorded needs whole sequences (seq layout); this is a \
                     paper-layout episode: use --protocol episodes or composed",
                    r.source.display()
                );
            }
            chosen.into_iter().cloned().collect()
        }
        Protocol::Episodes => episodes(&chosen)?,
        Protocol::Composed => composed(&chosen, opts)?,
    };
    let mut taken: BTreeMap<ShapeKind, usize> = BTreeMap::new();
    let recordings: Vec<Recording> = recordings
        .into_iter()
        .filter(|r| {
            let t = taken.entry(r.shape.kind()).or_default();
            *t += 1;
            opts.max_sequences == 0 || *t <= opts.max_sequences
        })
        .collect();
    if recordings.is_empty() {
        let why = match protocol {
            Protocol::Composed => format!(
                "composed sequences need 3 episodes of one object with {} frames together; try \
                 --compose-steps or --protocol episodes",
                opts.compose_steps
            ),
            _ => format!(
                "no contact episode has {} frames or more",
                touchtrack_data::paper::MIN_EPISODE_IMAGES
            ),
        };
        bail!(
            "{}: the {} split gives no sequence under --protocol {} ({why})",
            opts.data.display(),
            opts.split.name(),
            format!("{protocol:?}").to_lowercase()
        );
    }
    Ok(Selection {
        recordings,
        layout: ds.layout,
        protocol,
        calibration: BTreeMap::new(),
        warnings: Vec::new(),
        failed: Vec::new(),
        friction: BTreeMap::new(),
        perception: BTreeMap::new(),
        params: None,
        frame_timing: None,
    })
}

/// Without `--friction`, fall back to this μ for a shape the train split has no pushes of.
pub const DEFAULT_GEL_FRICTION: f64 = 0.4;

/// The sliding contact's μ for each shape of `selection`: `--friction`, or fitted on the train
/// split's poses (never on the scored recordings, unless they are the train split).
fn friction_by_shape(opts: &RunOptions, selection: &Selection) -> Result<BTreeMap<ShapeKind, f64>> {
    let shapes: std::collections::BTreeSet<ShapeKind> = selection
        .recordings
        .iter()
        .map(|r| r.shape.kind())
        .collect();
    if let Some(mu) = opts.friction {
        return Ok(shapes.into_iter().map(|k| (k, mu)).collect());
    }
    let ds = opts.dataset.open(&opts.data, true)?;
    let mut out = BTreeMap::new();
    for kind in shapes {
        let mut steps = Vec::new();
        let mut c2 = f64::NAN;
        for r in ds
            .recordings
            .iter()
            .filter(|r| r.split == touchtrack_data::Split::Train && r.shape.kind() == kind)
        {
            let sdf = touchtrack_track::eval::object_sdf(r)?;
            steps.extend(touchtrack_track::friction::push_steps(r, sdf.as_ref()));
            c2 = r.shape.limit_surface_ratio().powi(2);
        }
        let mu = touchtrack_track::friction::fit_friction(&steps, c2).unwrap_or_else(|| {
            eprintln!(
                "warning: no pushes of the {} in the train split to fit μ on: μ = {DEFAULT_GEL_FRICTION}",
                shape_name(kind)
            );
            DEFAULT_GEL_FRICTION
        });
        out.insert(kind, mu);
    }
    Ok(out)
}

/// Every contact episode of `chosen`, each on its own.
fn episodes(chosen: &[&Recording]) -> Result<Vec<Recording>> {
    let mut out = Vec::new();
    for r in chosen {
        match r.contact_source {
            ContactSource::Recorded => out.push((*r).clone()),
            ContactSource::Detect => out.extend(touchtrack_data::episodes_of(r)?),
        }
    }
    Ok(out)
}

/// The paper's composed test sequences from the episodes of `chosen`, per object.
fn composed(chosen: &[&Recording], opts: &RunOptions) -> Result<Vec<Recording>> {
    let eps = episodes(chosen)?;
    let mut groups: Vec<Vec<&Recording>> = Vec::new();
    for e in &eps {
        match groups.iter_mut().find(|g| g[0].shape == e.shape) {
            Some(g) => g.push(e),
            None => groups.push(vec![e]),
        }
    }
    let mut out = Vec::new();
    for g in groups {
        let c = ComposeOptions {
            episodes: 3,
            steps: opts.compose_steps,
            sequences: opts.compose_sequences,
            seed: opts.seed,
        };
        out.extend(touchtrack_data::compose(&g, &c)?);
    }
    Ok(out)
}

/// Refuses recordings the model was trained or calibrated on, unless allowed.
fn check_overlap(model: &TactileModel, recordings: &[Recording], opts: &RunOptions) -> Result<()> {
    let Some(p) = &model.transform.config.provenance else {
        if opts.allow_overlap {
            return Ok(());
        }
        bail!(
            "the model records no training provenance (trained before touchtrack recorded it), \
             so it cannot be checked against the test data: retrain it, or pass --allow-overlap"
        );
    };
    let refs: Vec<&Recording> = recordings.iter().collect();
    let seen = p.overlap(&refs);
    if seen.is_empty() || opts.allow_overlap {
        return Ok(());
    }
    let names: Vec<&str> = seen.iter().take(5).map(|r| r.id.as_str()).collect();
    bail!(
        "the model was trained or calibrated on {} of the {} recordings to report on ({}{}): \
         a report must not score data the model has seen. Use --split test (split rule {}), \
         a dataset simulated apart, or --allow-overlap to do it anyway",
        seen.len(),
        recordings.len(),
        names.join(", "),
        if seen.len() > 5 { ", …" } else { "" },
        p.split_rule
    )
}

/// Checks the recordings against what the model was trained on: another image size, a
/// shape or a contact class the model never trained on is warned about (its tactile factors
/// are then extrapolation), as is a model that does not record its domain.
fn domain_warnings(model: &TactileModel, recordings: &[Recording]) -> Result<Vec<String>> {
    let Some(d) = &model.transform.config.domain else {
        return Ok(vec![
            "the tactile model does not record what it was trained on (saved by an older \
             touchtrack), so its use on these recordings cannot be checked"
                .into(),
        ]);
    };
    let mut shapes = std::collections::BTreeSet::new();
    let mut classes = std::collections::BTreeSet::new();
    let mut sizes = std::collections::BTreeSet::new();
    let mut backgrounds: Vec<(String, f32)> = Vec::new();
    for r in recordings {
        if let Some(i) = r.images.first() {
            let (w, h) = image::image_dimensions(i)
                .map_err(|e| anyhow::anyhow!("{}: not a readable image: {e}", i.display()))?;
            if [w, h] != d.image_size {
                sizes.insert(format!("{w}×{h}"));
            }
        }
        if let Some(want) = d.background_rgb {
            let have = touchtrack_learn::data::background_rgb(r)?;
            let off = (0..3)
                .map(|c| (have[c] - want[c]).abs())
                .fold(0.0, f32::max);
            if off > touchtrack_learn::transform::BACKGROUND_TOLERANCE {
                backgrounds.push((r.id.clone(), off));
            }
        }
        let kind = r.shape.kind().name();
        if !d.shapes.iter().any(|s| s == kind) {
            shapes.insert(kind);
        }
        for c in r.class.iter().flatten() {
            if !d.classes.iter().any(|k| k == c.name()) {
                classes.insert(c.name());
            }
        }
    }
    let mut out = Vec::new();
    let list =
        |v: &std::collections::BTreeSet<&str>| v.iter().copied().collect::<Vec<_>>().join(", ");
    if !shapes.is_empty() {
        out.push(format!(
            "the tactile model was trained on {} only, not on {}: its tactile factors there are \
             extrapolation",
            d.shapes.join(", "),
            list(&shapes)
        ));
    }
    if !sizes.is_empty() {
        out.push(format!(
            "tactile images are {}, the model was trained on {}×{}: features come from images \
             resampled to the network's input, which the model never saw at this size",
            sizes.iter().cloned().collect::<Vec<_>>().join(", "),
            d.image_size[0],
            d.image_size[1]
        ));
    }
    if let (Some((worst, off)), Some(want)) = (
        backgrounds.iter().max_by(|a, b| a.1.total_cmp(&b.1)),
        d.background_rgb,
    ) {
        out.push(format!(
            "{} of {} recordings have a contact-free background more than {} grey levels from \
             the training sensor's (mean RGB {:.0}, {:.0}, {:.0}; worst {worst}, {off:.0} off): \
             another gel or lighting, which the model never saw",
            backgrounds.len(),
            recordings.len(),
            touchtrack_learn::transform::BACKGROUND_TOLERANCE,
            want[0],
            want[1],
            want[2]
        ));
    }
    if !classes.is_empty() {
        out.push(format!(
            "the tactile model had no training pairs of contact class {} (trained: {}): its \
             factors for those contacts are extrapolation",
            list(&classes),
            d.classes.join(", ")
        ));
    }
    Ok(out)
}

/// The dataset's provenance as its manifest states it (generator, seed, world), for reports.
pub fn data_provenance(data: &Path) -> serde_json::Map<String, serde_json::Value> {
    let manifest = touchtrack_data::manifest::find_manifest_root(data).and_then(|root| {
        touchtrack_data::Manifest::read(&root.join(touchtrack_data::MANIFEST)).ok()
    });
    let Some(m) = manifest else {
        let mut out = serde_json::Map::new();
        out.insert(
            "note".into(),
            json!("no manifest.json: a recording, not a touchtrack simulation; its world is the real one"),
        );
        return out;
    };
    let mut info = m.info.clone();
    if let Some(level) = info.get("world_level").and_then(|v| v.as_f64()) {
        let name = match level {
            0.0 => "ideal".to_string(),
            0.5 => "realistic".to_string(),
            1.0 => "hard".to_string(),
            l => format!("level {l}"),
        };
        info.insert("world".into(), json!(name));
    }
    info.remove("layouts");
    info
}

/// The tracker settings `eval` and `track` apply to every recording (on top of the
/// defaults), and θ from `--params`.
#[derive(Clone, Debug)]
struct TrackSettings {
    sensor_noise: Option<Vec<f64>>,
    full_tactile: bool,
    relin_threshold: f64,
    relin_skip: usize,
    fixed_lag: Option<usize>,
    friction: BTreeMap<ShapeKind, f64>,
    robust: touchtrack_track::RobustLoss,
    consistency: Option<touchtrack_track::TactileConsistency>,
}

impl TrackSettings {
    fn configure(&self, c: &mut TrackerConfig, r: &Recording, params: &TrackerParams) {
        if let Some(n) = &self.sensor_noise {
            c.sigmas.ee_prior = [n[0], n[0], n[1]];
        }
        c.full_tactile = self.full_tactile;
        c.relinearize_threshold = self.relin_threshold;
        c.relinearize_skip = self.relin_skip;
        c.fixed_lag_steps = self.fixed_lag;
        c.gel_friction = self.friction.get(&r.shape.kind()).copied();
        c.robust = self.robust;
        c.consistency = self.consistency;
        touchtrack_track::params::apply(params, c);
    }
}

/// A selection of recordings perceived once, ready to be tracked in any mode with any θ.
pub struct Prepared {
    /// The tactile model (`--model`).
    pub model: Option<Arc<TactileModel>>,
    /// The recordings.
    pub selection: Selection,
    /// Each recording's perception (or why it failed).
    pub perceived: Vec<std::result::Result<touchtrack_track::eval::Perceived, String>>,
    sigma: TactileSigma,
    settings: TrackSettings,
}

/// Loads the model, selects the recordings and perceives each once.
pub fn prepare(opts: &RunOptions, modes: &[Mode]) -> Result<Prepared> {
    opts.validate()?;
    let model = match &opts.model {
        Some(dir) => Some(Arc::new(TactileModel::load(dir, None).with_context(
            || format!("loading the tactile model {}", dir.display()),
        )?)),
        None => None,
    };
    if let Some(m) = modes.iter().find(|m| m.needs_model()) {
        if model.is_none() {
            bail!(
                "mode {} needs --model DIR (from `touchtrack train transform`)",
                m.name()
            );
        }
    }
    let mut selection = select_recordings(opts)?;
    if let Some(m) = model
        .as_deref()
        .filter(|_| modes.iter().any(|m| m.needs_model()))
    {
        check_overlap(m, &selection.recordings, opts)?;
    }
    if let Some(m) = model.as_deref() {
        selection.warnings = domain_warnings(m, &selection.recordings)?;
        for w in &selection.warnings {
            eprintln!("warning: {w}");
        }
    }
    let seqs = &selection.recordings;
    let pb = progress_bar(seqs.len() as u64, "perceive", opts.json)?;
    // The const mode needs the class per frame too, and the class comes from the image.
    let use_model = modes.iter().any(|m| m.needs_model());
    let class_source = ClassSource::from(opts.class_source);
    let perceived: Vec<std::result::Result<_, String>> = seqs
        .par_iter()
        .map(|s| {
            let model = if use_model { model.as_deref() } else { None };
            let p = perceive(s, model, class_source);
            pb.inc(1);
            p.map_err(|e| e.to_string())
        })
        .collect();
    pb.finish_and_clear();
    let friction = match opts.physics {
        GelPhysics::Sticking => BTreeMap::new(),
        GelPhysics::Sliding => friction_by_shape(opts, &selection)?,
    };
    selection.friction = friction
        .iter()
        .map(|(k, mu)| (shape_name(*k).to_string(), *mu))
        .collect();
    let settings = TrackSettings {
        sensor_noise: opts.sensor_noise.clone(),
        full_tactile: opts.tactile == TactileFactor::Full,
        relin_threshold: opts.relin_threshold,
        relin_skip: opts.relin_skip,
        fixed_lag: opts.effective_fixed_lag(),
        friction,
        robust: opts.robust.loss(),
        consistency: (opts.tactile_check_deg > 0.0).then(|| touchtrack_track::TactileConsistency {
            threshold: opts.tactile_check_deg.to_radians(),
            inflation: opts.tactile_check_inflation,
            ..Default::default()
        }),
    };
    let learned_sigma = model
        .as_deref()
        .is_some_and(|m| m.transform.config.uncertainty.is_some());
    let learned = TactileSigma::Learned {
        pairs_per_step: DEFAULT_TACTILE_WINDOW.1 - DEFAULT_TACTILE_WINDOW.0,
    };
    let sigma = match opts.tactile_sigma {
        SigmaChoice::Auto if learned_sigma => learned,
        SigmaChoice::Learned => learned,
        SigmaChoice::Auto | SigmaChoice::Model => TactileSigma::Model(opts.sigma_scale),
        SigmaChoice::Paper => TactileSigma::Paper,
    };
    Ok(Prepared {
        model,
        selection,
        perceived,
        sigma,
        settings,
    })
}

impl Prepared {
    /// Tracks every perceived recording (of `subset`, or all) in every mode with θ (per
    /// recording: `params` picks it, e.g. by shape), in parallel; per job the recording's
    /// index and the run (or its error), in recording-then-mode order.
    pub fn track(
        &self,
        modes: &[Mode],
        params: &(dyn Fn(&Recording) -> TrackerParams + Sync),
        subset: Option<&[usize]>,
        pb: &indicatif::ProgressBar,
    ) -> Vec<(usize, std::result::Result<SequenceRun, String>)> {
        let seqs = &self.selection.recordings;
        let jobs: Vec<(usize, Mode)> = (0..seqs.len())
            .filter(|&i| self.perceived[i].is_ok() && subset.is_none_or(|s| s.contains(&i)))
            .flat_map(|i| modes.iter().map(move |m| (i, *m)))
            .collect();
        let configure =
            |c: &mut TrackerConfig, r: &Recording| self.settings.configure(c, r, &params(r));
        jobs.par_iter()
            .map(|&(i, m)| {
                let r = match &self.perceived[i] {
                    Ok(p) => {
                        run_sequence(&seqs[i], p, m, self.model.as_ref(), self.sigma, &configure)
                            .map_err(|e| format!("mode {}: {e}", m.name()))
                    }
                    Err(e) => Err(e.clone()),
                };
                pb.inc(1);
                pb.set_message(format!("{} {}", seqs[i].id, m.name()));
                (i, r)
            })
            .collect()
    }

    /// The learnt mode's per-frame wall time on the recordings `indices` whose images decide
    /// contact: each tracked once more, online through `TouchTracker`, one at a time on one
    /// thread (rayon and the network's kernels confined to it), so nothing else runs while a
    /// frame is timed. `None` without a model or such recordings.
    pub fn time_frames(
        &self,
        params: &(dyn Fn(&Recording) -> TrackerParams + Sync),
        indices: &[usize],
        quiet: bool,
    ) -> Result<Option<(FrameFigures, BTreeMap<String, FrameFigures>)>> {
        let Some(model) = &self.model else {
            return Ok(None);
        };
        let seqs = &self.selection.recordings;
        let timed: Vec<usize> = indices
            .iter()
            .copied()
            .filter(|&i| seqs[i].background.is_none())
            .collect();
        if timed.is_empty() {
            return Ok(None);
        }
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
        let pb = progress_bar(timed.len() as u64, "time frames", quiet)?;
        let mut by_shape: BTreeMap<String, Vec<FrameTimes>> = BTreeMap::new();
        for &i in &timed {
            let r = &seqs[i];
            let mut config = touchtrack_track::eval::tracker_config(r);
            self.settings.configure(&mut config, r, &params(r));
            let times = pool
                .install(|| touchtrack_track::eval::time_frames(r, model, self.sigma, config))
                .with_context(|| format!("timing the frames of {}", r.id))?;
            by_shape
                .entry(shape_name(r.shape.kind()).to_string())
                .or_default()
                .push(times);
            pb.inc(1);
        }
        pb.finish_and_clear();
        let all: Vec<&FrameTimes> = by_shape.values().flatten().collect();
        let figures = by_shape
            .iter()
            .map(|(k, v)| (k.clone(), FrameFigures::of(&v.iter().collect::<Vec<_>>())))
            .collect();
        Ok(Some((FrameFigures::of(&all), figures)))
    }

    /// Jobs one [`Prepared::track`] runs.
    pub fn jobs(&self, modes: &[Mode]) -> usize {
        self.perceived.iter().filter(|p| p.is_ok()).count() * modes.len()
    }
}

/// θ from `--params` (`None` without it), refused when it was fitted on a recording to be
/// scored, unless `--allow-overlap`.
fn load_params(opts: &RunOptions, recordings: &[Recording]) -> Result<Option<TrackerParamsFile>> {
    let Some(path) = &opts.params else {
        return Ok(None);
    };
    let file = TrackerParamsFile::read(path)?;
    if file.data.kind != "gel" {
        eprintln!(
            "warning: {}: θ was fitted on {}, not gel recordings; its multipliers are applied \
             to every shape",
            path.display(),
            file.data.kind
        );
    }
    let refs: Vec<&Recording> = recordings.iter().collect();
    let seen = file.overlap(&refs);
    if !seen.is_empty() && !opts.allow_overlap {
        let names: Vec<&str> = seen.iter().take(5).map(|r| r.id.as_str()).collect();
        bail!(
            "{}: θ was fitted or validated on {} of the {} recordings to report on ({}{}): \
             score another split or dataset, or pass --allow-overlap",
            path.display(),
            seen.len(),
            recordings.len(),
            names.join(", "),
            if seen.len() > 5 { ", …" } else { "" }
        );
    }
    Ok(Some(file))
}

/// Loads the model, perceives every sequence once and runs each mode on each.
pub fn run_modes(opts: &RunOptions, modes: &[Mode]) -> Result<(Vec<SequenceRun>, Selection)> {
    let prepared = prepare(opts, modes)?;
    let file = load_params(opts, &prepared.selection.recordings)?;
    let params = |r: &Recording| match &file {
        Some(f) => f.for_shape(shape_name(r.shape.kind())).clone(),
        None => TrackerParams::default(),
    };
    let pb = progress_bar(prepared.jobs(modes) as u64, "track", opts.json)?;
    let results = prepared.track(modes, &params, None, &pb);
    let fitted = file.as_ref().map(|f| f.params_by_shape());
    pb.finish_and_clear();
    let tracked: Vec<usize> = results
        .iter()
        .filter(|(_, r)| r.is_ok())
        .map(|(i, _)| *i)
        .collect();
    let timing = match modes.contains(&Mode::Learnt) && !opts.skip_frame_timing {
        true => prepared.time_frames(&params, &tracked, opts.json)?,
        false => None,
    };
    let Prepared {
        model,
        mut selection,
        perceived,
        ..
    } = prepared;
    let (runs, perceived) = keep_scored(&mut selection, perceived, results)?;
    selection.perception = perception_checks(&selection.recordings, &perceived);
    selection.frame_timing = timing;
    selection.params = fitted;
    if let (Some(m), true) = (model.as_deref(), modes.contains(&Mode::Learnt)) {
        selection.calibration = calibration_by_shape(&selection.recordings, &perceived, m)?;
    }
    Ok((runs, selection))
}

/// One recording that could not be tracked, and why.
#[derive(Clone, Debug, serde::Serialize)]
pub struct FailedRecording {
    /// Its id.
    pub id: String,
    /// Its file.
    pub file: String,
    /// The error.
    pub error: String,
}

/// Keeps the recordings every mode tracked (a recording scored in some modes only would skew
/// the comparison between them) and moves the others, with their error, to
/// `selection.failed`; refuses when none is left.
fn keep_scored(
    selection: &mut Selection,
    perceived: Vec<Result<touchtrack_track::eval::Perceived, String>>,
    results: Vec<(usize, Result<SequenceRun, String>)>,
) -> Result<(Vec<SequenceRun>, Vec<touchtrack_track::eval::Perceived>)> {
    let mut error: BTreeMap<usize, String> = BTreeMap::new();
    for (i, p) in perceived.iter().enumerate() {
        if let Err(e) = p {
            error.insert(i, e.clone());
        }
    }
    for (i, r) in &results {
        if let Err(e) = r {
            error.entry(*i).or_insert_with(|| e.clone());
        }
    }
    let recordings = std::mem::take(&mut selection.recordings);
    if error.len() == recordings.len() {
        let list: Vec<String> = error.values().take(5).cloned().collect();
        bail!(
            "none of the {} recordings could be tracked: {}",
            recordings.len(),
            list.join("; ")
        );
    }
    for (i, e) in &error {
        eprintln!(
            "error: {}: {e} (left out of the figures)",
            recordings[*i].id
        );
    }
    let mut kept_perceived = Vec::new();
    for (i, (rec, p)) in recordings.into_iter().zip(perceived).enumerate() {
        match (error.get(&i), p) {
            (None, Ok(p)) => {
                selection.recordings.push(rec);
                kept_perceived.push(p);
            }
            (e, _) => selection.failed.push(FailedRecording {
                id: rec.id.clone(),
                file: rec.source.display().to_string(),
                error: e.cloned().unwrap_or_default(),
            }),
        }
    }
    let runs = results
        .into_iter()
        .filter(|(i, _)| !error.contains_key(i))
        .filter_map(|(_, r)| r.ok())
        .collect();
    Ok((runs, kept_perceived))
}

/// `--class` on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ClassSourceName {
    /// From the image.
    Image,
    /// The recording's labels.
    Labels,
}

impl From<ClassSourceName> for ClassSource {
    fn from(c: ClassSourceName) -> ClassSource {
        match c {
            ClassSourceName::Image => ClassSource::Image,
            ClassSourceName::Labels => ClassSource::Labels,
        }
    }
}

/// What perception inferred against what the recordings say, per shape: scores only.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct PerceptionCheck {
    /// Contact frames whose class was inferred where a label exists.
    pub class_frames: usize,
    /// The share of them whose inferred class is the label.
    pub class_agreement: f64,
    /// Frames.
    pub frames: usize,
    /// The share whose detected contact differs from the recording's contact flag.
    pub contact_disagreement: f64,
}

/// [`PerceptionCheck`] per shape of the kept recordings.
fn perception_checks(
    recordings: &[Recording],
    perceived: &[touchtrack_track::eval::Perceived],
) -> BTreeMap<String, PerceptionCheck> {
    let mut sums: BTreeMap<String, [usize; 4]> = BTreeMap::new();
    for (r, p) in recordings.iter().zip(perceived) {
        let e = sums
            .entry(shape_name(r.shape.kind()).to_string())
            .or_default();
        e[0] += p.class_checked[0];
        e[1] += p.class_checked[1];
        e[2] += r.len();
        e[3] += p.contact_disagreements;
    }
    let share = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    sums.into_iter()
        .map(|(k, [n, agree, frames, differ])| {
            let check = PerceptionCheck {
                class_frames: n,
                class_agreement: share(agree, n),
                frames,
                contact_disagreement: share(differ, frames),
            };
            (k, check)
        })
        .collect()
}

/// Tracking modes on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ModeName {
    /// No tactile factors (physics, geometry and kinematics only).
    NoTactile,
    /// The mean training target for every pair.
    Const,
    /// The trained network.
    Learnt,
    /// The true relative sensor pose.
    Oracle,
}

impl From<ModeName> for Mode {
    fn from(m: ModeName) -> Mode {
        match m {
            ModeName::NoTactile => Mode::NoTactile,
            ModeName::Const => Mode::Const,
            ModeName::Learnt => Mode::Learnt,
            ModeName::Oracle => Mode::Oracle,
        }
    }
}

/// The modes of a `--modes` list, each once, in the order given.
pub fn modes_of(names: &[ModeName]) -> Vec<Mode> {
    let mut out: Vec<Mode> = Vec::new();
    for &m in names {
        if !out.contains(&m.into()) {
            out.push(m.into());
        }
    }
    out
}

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
    /// Where each frame's contact class came from (`image`: what a robot has; `labels`: the
    /// recordings' ground truth).
    pub class_source: ClassSource,
    /// Inferred class and detected contact against the recordings' labels and contact, per
    /// shape: the labels score perception here, they decide nothing with `class_source`
    /// `image`.
    pub perception_check: BTreeMap<String, PerceptionCheck>,
    /// The robust loss on the pushing, SDF and tactile factors.
    pub robust: String,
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
        class_source: opts.class_source.into(),
        perception_check: selection.perception.clone(),
        robust: opts.robust.loss().name().to_string(),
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

/// Prints the calibration of the model's σ per shape.
fn print_calibration(metrics: &EvalMetrics) {
    if metrics.tactile_calibration.is_empty() {
        return;
    }
    println!(
        "tactile σ calibration on the {} pairs ([tx, ty, θ]; Gaussian: 68.3 / 95.4 per component, 19.9 / 73.9 in 3-D)",
        metrics.split
    );
    let pct = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{:.1}", 100.0 * x))
            .collect::<Vec<_>>()
            .join(" ")
    };
    for (shape, c) in &metrics.tactile_calibration {
        println!(
            "{shape:<18} pairs {:>6}  within 1σ {:<16} within 2σ {:<16} 3-D ellipsoids {:<10} NLL {:>7.2}  median σ {:.2} mm {:.2} mm {:.2}°",
            c.pairs,
            pct(&c.within_1sigma),
            pct(&c.within_2sigma),
            pct(&c.within_ellipsoid),
            c.nll,
            1e3 * c.median_sigma[0],
            1e3 * c.median_sigma[1],
            c.median_sigma[2].to_degrees()
        );
    }
    // +y of the sensor runs along a flat edge it presses on: sliding there leaves the image
    // unchanged, so the learnt σ along the edge should dwarf the σ across it.
    if let Some(c) = metrics.tactile_calibration.get("class:rect-edges") {
        println!(
            "rect edges: median σ along the edge (ty) / across it (tx) = {:.1}",
            c.median_sigma[1] / c.median_sigma[0]
        );
    }
}

/// Prints the table of an evaluation's metrics.
pub fn print_table(metrics: &EvalMetrics) {
    println!(
        "{:<6} {:<11} {:>4} {:>16} {:>16} {:>14} {:>12} {:>12}",
        "shape",
        "mode",
        "seqs",
        "trans mm (IQR)",
        "axis mm",
        "rot deg (IQR)",
        "causal mm",
        "causal deg"
    );
    let summary = &metrics.summary;
    for (shape, modes) in &summary.shapes {
        for m in Mode::ALL {
            let Some(s) = modes.get(m.name()) else {
                continue;
            };
            println!(
                "{:<6} {:<11} {:>4} {:>6.2} ({:>4.1}-{:>4.1}) {:>16.2} {:>5.2} ({:.1}-{:.1}) {:>12.2} {:>12.2}",
                shape,
                m.name(),
                s.sequences,
                s.rmse_trans_mm_median,
                s.rmse_trans_mm_iqr[0],
                s.rmse_trans_mm_iqr[1],
                s.rmse_trans_axis_mm_median,
                s.rmse_rot_deg_median,
                s.rmse_rot_deg_iqr[0],
                s.rmse_rot_deg_iqr[1],
                s.causal_trans_mm_median,
                s.causal_rot_deg_median,
            );
        }
    }
    println!(
        "update time: median {:.3} ms, p99 {:.3} ms, max {:.3} ms over {} updates (in contact: median {:.3} ms, p99 {:.3} ms)",
        summary.runtime_ms_median,
        summary.runtime_ms_p99,
        summary.runtime_ms_max,
        summary.updates,
        summary.runtime_ms_contact_median,
        summary.runtime_ms_contact_p99,
    );
    if let Some(f) = &metrics.frame_timing {
        println!(
            "per frame, image to pose (learnt, one thread): median {:.2} ms, p99 {:.2} ms, max {:.2} ms over {} frames; in contact median {:.2} ms, p99 {:.2} ms, max {:.2} ms ({} frames)",
            f.frame_ms_median, f.frame_ms_p99, f.frame_ms_max, f.timed_frames,
            f.frame_ms_contact_median, f.frame_ms_contact_p99, f.frame_ms_contact_max, f.timed_contact_frames,
        );
        let stages: Vec<String> = f
            .stages_ms_contact
            .iter()
            .map(|(k, [m, p])| format!("{k} {m:.3}/{p:.3}"))
            .collect();
        println!(
            "  in contact by stage, median/p99 ms: {}",
            stages.join(", ")
        );
    }
    print_perception(metrics);
    let flagged = flagged_streams(metrics);
    if !flagged.is_empty() {
        println!(
            "tactile stream flagged as disagreeing with the physics (down-weighted) in: {}",
            flagged.join(", ")
        );
    }
    print_calibration(metrics);
}

/// How perception compares with the labels, a phrase per shape.
pub fn perception_checks_text(metrics: &EvalMetrics) -> Vec<String> {
    metrics
        .perception_check
        .iter()
        .map(|(k, c)| {
            let class = match c.class_frames {
                0 => String::new(),
                n => format!(
                    "class right on {:.1}% of {n} frames, ",
                    100.0 * c.class_agreement
                ),
            };
            let contact = 100.0 * c.contact_disagreement;
            format!("{k}: {class}detected contact differs on {contact:.1}%")
        })
        .collect()
}

/// Prints how perception compares with the labels, per shape.
fn print_perception(metrics: &EvalMetrics) {
    let checks = perception_checks_text(metrics);
    if !checks.is_empty() {
        let source = match metrics.class_source {
            ClassSource::Image => "class from the image",
            ClassSource::Labels => "class from the labels",
        };
        println!(
            "perception against the labels ({source}; labels only score): {}",
            checks.join("; ")
        );
    }
}

/// Where the tactile check flagged the stream: `shape mode n/m (k steps each)` per shape and
/// mode with a flagged sequence.
pub fn flagged_streams(metrics: &EvalMetrics) -> Vec<String> {
    let mut out = Vec::new();
    for (shape, modes) in &metrics.summary.shapes {
        for (mode, s) in modes
            .iter()
            .filter(|(_, s)| s.tactile_flagged_sequences > 0)
        {
            out.push(format!(
                "{shape} {mode} {}/{} ({:.0} steps each)",
                s.tactile_flagged_sequences, s.sequences, s.tactile_flagged_steps_mean
            ));
        }
    }
    out
}

/// Runs `touchtrack track`.
pub fn run_track(args: &TrackArgs) -> Result<i32> {
    let mode = [Mode::from(args.mode)];
    args.run.validate()?;
    let overwrite = args.run.prepare_output(&args.out)?;
    let (runs, selection) = run_modes(&args.run, &mode)?;
    let metrics = metrics_json(&runs, &selection, &args.run);
    // One file per recording, named by its path in the dataset (ids are unique there; the
    // names are made safe and distinct again, so no two estimates can share a file).
    let ids: Vec<String> = runs.iter().map(|r| r.id.clone()).collect();
    let files: Vec<String> =
        touchtrack_io::unique_output_names(&ids, true, &[".json", ".mcap"], &["summary.json"])
            .into_iter()
            .map(|n| format!("{n}.json"))
            .collect();
    crate::commands::write_dir(&args.out, overwrite, |dir| {
        for (r, file) in runs.iter().zip(&files) {
            let rows: Vec<serde_json::Value> = (0..r.truth.len())
                .map(|t| {
                    json!({
                        "t": t,
                        "contact_detected": r.contact[t],
                        "estimate": [r.estimate[t].x, r.estimate[t].y, r.estimate[t].theta],
                        "causal": [r.causal[t].x, r.causal[t].y, r.causal[t].theta],
                        "truth": [r.truth[t].x, r.truth[t].y, r.truth[t].theta],
                        "sensor_measured": [r.sensor[t].x, r.sensor[t].y, r.sensor[t].theta],
                        "update_ms": r.update_ms[t],
                        "smoothed_covariance": r.smoothed_covariance.get(t).copied().flatten(),
                        "relinearized": r.solver_work[t][0],
                        "reeliminated": r.solver_work[t][1],
                    })
                })
                .collect();
            let doc = json!({
                "sequence": r.name, "id": r.id, "shape": shape_name(r.shape),
                "mode": r.mode.name(), "final": r.final_smoothed(),
                "causal_rmse": r.causal_rmse(), "steps": rows,
            });
            let path = dir.join(file);
            if let Some(parent) = path.parent() {
                std::fs::create_dir_all(parent)?;
            }
            std::fs::write(&path, serde_json::to_string_pretty(&doc)?)?;
            if args.mcap {
                write_sequence_mcap(&path.with_extension("mcap"), &[r], &selection.recordings)?;
            }
        }
        let mut summary = metrics.to_json();
        summary["estimates"] = runs
            .iter()
            .zip(&files)
            .map(|(r, f)| json!({"id": r.id, "file": f}))
            .collect();
        std::fs::write(
            dir.join("summary.json"),
            serde_json::to_string_pretty(&summary)?,
        )?;
        Ok(())
    })?;
    if args.run.json {
        println!("{}", serde_json::to_string_pretty(&metrics.to_json())?);
    } else {
        print_table(&metrics);
        println!("estimates → {}", args.out.display());
    }
    Ok(exit_status(&metrics))
}

/// One recording's runs (one per mode; a single run's channels unprefixed) for viewers
/// (`touchtrack_ros::viewer`), its tactile images from its recording.
fn write_sequence_mcap(path: &Path, runs: &[&SequenceRun], recordings: &[Recording]) -> Result<()> {
    let Some(first) = runs.first() else {
        return Ok(());
    };
    let rec = recordings.iter().find(|x| x.id == first.id);
    let rate = rec.map_or(30.0, |x| x.rate_hz);
    let times: Vec<f64> = (0..first.truth.len()).map(|t| t as f64 / rate).collect();
    let truth: Vec<Option<touchtrack_geometry::Pose2>> =
        first.truth.iter().copied().map(Some).collect();
    let single = runs.len() == 1;
    touchtrack_ros::viewer::write_tracked(
        path,
        &touchtrack_ros::viewer::TrackedLog {
            times: &times,
            estimates: runs
                .iter()
                .map(|r| touchtrack_ros::viewer::Estimate {
                    name: if single { "" } else { r.mode.name() },
                    smoothed: &r.estimate,
                    smoothed_covariance: &r.smoothed_covariance,
                    causal: &r.causal,
                })
                .collect(),
            truth: &truth,
            probe: &first.sensor,
            contact: &first.contact,
            images: rec.map_or(&[][..], |x| &x.images[..]),
        },
    )?;
    Ok(())
}

/// 0 when every recording was scored, 2 when some could not be tracked (they are listed in
/// `failed`; all failing is an error, status 1).
pub fn exit_status(metrics: &EvalMetrics) -> i32 {
    if metrics.n_failed > 0 {
        eprintln!(
            "{} of {} recordings could not be tracked (listed under \"failed\"); the figures \
             are over the other {}",
            metrics.n_failed,
            metrics.n_failed + metrics.n_scored,
            metrics.n_scored
        );
        crate::commands::pushlog::SOME_FAILED
    } else {
        0
    }
}

/// Evaluates and writes the report; returns the metrics.
pub fn evaluate(args: &EvalArgs, quiet: bool) -> Result<EvalMetrics> {
    let modes = match modes_of(&args.modes) {
        m if !m.is_empty() => m,
        _ if args.run.model.is_some() => Mode::ALL.to_vec(),
        _ => vec![Mode::NoTactile, Mode::Oracle],
    };
    args.run.validate()?;
    let overwrite = args.run.prepare_output(&args.out)?;
    let opts = RunOptions {
        json: quiet,
        ..args.run.clone()
    };
    let (runs, selection) = run_modes(&opts, &modes)?;
    let metrics = metrics_json(&runs, &selection, &args.run);
    let mcaps = |dir: &Path| -> Result<()> {
        if !args.mcap {
            return Ok(());
        }
        let ids: Vec<String> = selection.recordings.iter().map(|r| r.id.clone()).collect();
        // Flat names, safe and distinct (ids are paths in the dataset).
        let names = touchtrack_io::unique_names(&ids, false);
        std::fs::create_dir_all(dir.join("mcap"))?;
        for (id, name) in ids.iter().zip(&names) {
            let of_it: Vec<&SequenceRun> = runs.iter().filter(|r| &r.id == id).collect();
            let file = dir.join("mcap").join(format!("{name}.mcap"));
            write_sequence_mcap(&file, &of_it, &selection.recordings)?;
        }
        Ok(())
    };
    report::write_report(&args.out, overwrite, &runs, &metrics, &mcaps)?;
    Ok(metrics)
}

/// Runs `touchtrack eval`; returns the exit status ([`exit_status`]).
pub fn run_eval(args: &EvalArgs) -> Result<i32> {
    let metrics = evaluate(args, args.run.json)?;
    if args.run.json {
        println!("{}", serde_json::to_string_pretty(&metrics.to_json())?);
    } else {
        print_table(&metrics);
        println!("report → {}", args.out.join("report.html").display());
    }
    Ok(exit_status(&metrics))
}
