//! What a `track` or `eval` run is given: the recordings, the modes, the tracker's options.

use crate::commands::dataset::DataOptions;
use anyhow::Result;
use clap::builder::TypedValueParser as _;
use clap::{Args, ValueEnum};
use std::path::{Path, PathBuf};
use touchtrack_track::eval::{ClassSource, Mode};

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
    pub(crate) fn name(&self) -> &'static str {
        match self {
            Split::Test => "test",
            Split::Validation => "validation",
            Split::Train => "train",
            Split::All => "all",
        }
    }

    pub(crate) fn admits(&self, s: touchtrack_data::Split) -> bool {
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
    /// Coulomb friction μ (`--friction`, or fitted on the train and validation splits'
    /// poses, given their true rotations): sticks inside the motion cone, slides along its
    /// edge outside.
    Sliding,
}

/// Tactile factor variant.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum TactileFactor {
    /// Full SE(2) for the oracle, whose translation is true (it states a slide along the
    /// surface that touch alone cannot see and the sticking physics denies); rotation only
    /// for the learnt and const modes, whose translation along a flat edge or a disc's
    /// rim is unobservable from the image (measured worse on a validation dataset, see
    /// docs/results.md).
    Auto,
    /// Rotation only (the paper's; with a β-NLL model, its learnt σ of θ).
    Rotation,
    /// Full SE(2) (with a β-NLL model, its learnt σ of `[tx, ty, θ]`; measured no better than
    /// rotation only on validation, see docs/guide.md).
    Full,
}

impl TactileFactor {
    /// Whether `mode`'s tactile factors constrain the full relative pose.
    pub fn full_for(self, mode: Mode) -> bool {
        match self {
            TactileFactor::Auto => mode == Mode::Oracle,
            TactileFactor::Rotation => false,
            TactileFactor::Full => true,
        }
    }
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
    #[arg(long, value_enum, default_value = "auto")]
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
    /// Re-eliminate every update the general way (no root-extension fast path): the same
    /// system, the figures equal within the wildfire threshold's reach, for comparing the two.
    #[arg(long)]
    pub general_path: bool,
    /// The gel pusher's contact physics (sliding: measured no worse than sticking on any
    /// shape of a validation dataset and better on the rectangle, see docs/results.md).
    #[arg(long, value_enum, default_value = "sliding")]
    pub physics: GelPhysics,
    /// Where each frame's contact class comes from: the image (the model's classifier, where
    /// validation chose one; the shape's default class otherwise) or the recording's labels
    /// (ground truth, for comparison).
    #[arg(long = "class", value_enum, default_value = "image")]
    pub class_source: ClassSourceName,
    /// Pusher–object friction μ of `--physics sliding` (default: fitted per shape on the
    /// dataset's train split and, unless it is scored, its validation split, from their
    /// poses).
    #[arg(long, allow_negative_numbers = true)]
    pub friction: Option<f64>,
    /// Robust loss on the pushing, SDF and tactile factors.
    #[arg(long, value_enum, default_value = "none")]
    pub robust: crate::commands::pushlog::RobustChoice,
    /// Add each contact frame's absolute reading of where the contact sits on the gel (the
    /// model's gel-contact readout in `learnt` mode, the truth's in `oracle`; a model trained
    /// before the readout existed has none). `false` tracks with the relative pairs alone.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub gel_contact: bool,
    /// With the sliding gel, push on an episode's first step of contact (the pusher's motion
    /// counted once the gel reached the object); `false` keeps the object at rest through it,
    /// as before the fifteenth session (docs/results.md compares the two).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub first_contact_push: bool,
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
    /// Which recordings the sliding contact's μ is fitted on (without `--friction`).
    #[arg(skip)]
    pub friction_fit: FrictionFit,
}

/// Which recordings of the dataset the sliding gel contact's μ is fitted on
/// ([`touchtrack_track::friction`]; poses only, never the network's output).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum FrictionFit {
    /// The train split, and the validation split too unless it is scored (`--split
    /// validation` or `all`). A demo's train split holds 8 sequences a shape; with its 4
    /// validation sequences a rectangle's fit falls below μ 0.4 less often. Below 0.4 the
    /// rectangle's fusion loses to its physics 2.5–3.5 times as often (docs/results.md).
    #[default]
    Unscored,
    /// The train and validation splits, whatever is scored: `fit`, whose θ is then used on
    /// the test split with the μ fitted there.
    TrainAndValidation,
}

impl FrictionFit {
    /// Whether μ is fitted on the recordings of `split` when `scored` is evaluated (the test
    /// split never).
    pub fn uses(self, split: touchtrack_data::Split, scored: Split) -> bool {
        match split {
            touchtrack_data::Split::Train => true,
            touchtrack_data::Split::Validation => self.uses_validation(scored),
            touchtrack_data::Split::Test => false,
        }
    }

    /// The splits μ is fitted on when `scored` is evaluated, by name.
    pub fn splits(self, scored: Split) -> &'static [&'static str] {
        match self.uses_validation(scored) {
            true => &["train", "validation"],
            false => &["train"],
        }
    }

    /// Whether the validation split joins the train split in the fit.
    pub fn uses_validation(self, scored: Split) -> bool {
        match self {
            FrictionFit::TrainAndValidation => true,
            FrictionFit::Unscored => !matches!(scored, Split::Validation | Split::All),
        }
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use touchtrack_data::Split as Data;

    #[test]
    fn the_friction_fit_borrows_the_validation_poses_only_when_they_are_not_scored() {
        let fit = FrictionFit::default();
        assert!(fit.uses(Data::Train, Split::Test) && fit.uses(Data::Validation, Split::Test));
        assert!(fit.uses(Data::Validation, Split::Train));
        for scored in [Split::Validation, Split::All] {
            assert!(fit.uses(Data::Train, scored) && !fit.uses(Data::Validation, scored));
        }
        let pooled = FrictionFit::TrainAndValidation;
        for scored in [Split::Test, Split::Validation, Split::Train, Split::All] {
            assert!(pooled.uses(Data::Validation, scored));
            assert!(!fit.uses(Data::Test, scored) && !pooled.uses(Data::Test, scored));
        }
    }
}
