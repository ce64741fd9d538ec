//! Every pipeline's configuration built in code: `new` takes what the command line requires
//! and gives every other field the flag's default, so `demo`, `bench robustness`, the Python
//! bindings and any other caller build a run by struct update (`EvalArgs { modes, ..
//! EvalArgs::new(data, out) }`) instead of argv strings. The test below checks each against
//! the command line's own defaults, so the two cannot drift apart.

use crate::commands::dataset::DataOptions;
use crate::commands::dataset::ShapeName;
use crate::commands::eval::{
    ClassSourceName, EvalArgs, FrictionFit, GelPhysics, RunOptions, SigmaChoice, Split,
    TactileFactor, DEFAULT_SIGMA_SCALE,
};
use crate::commands::fit::{FitArgs, FitMethod, ObjectiveChoice};
use crate::commands::import::ImportGelArgs;
use crate::commands::pushlog::{
    ContactChoice, LimitSurfaceChoice, LogEstimatorFlags, ObjectFlags, PhysicsChoice,
    RecordingFlags, RobustChoice, TrackLogArgs,
};
use crate::commands::simulate::{ImageSize, ShapeChoice, SimulateArgs, WorldChoice};
use crate::commands::solve::{Method, SolveArgs};
use crate::commands::train::{
    AngleChoice, FeatureChoice, FeaturesArgs, LossChoice, LossWeights, ModelChoice, Preset,
    TransformArgs,
};
use std::path::PathBuf;
use touchtrack_data::SplitRule;
use touchtrack_track::pushlog::{
    DEFAULT_FORCE_DIRECTION_SIGMA, DEFAULT_FORCE_FRICTION, DEFAULT_PROBE_FRICTION,
    DEFAULT_QS_PER_SECOND, DEFAULT_SDF_SIGMA,
};
use touchtrack_track::TactileConsistency;

impl SimulateArgs {
    /// `touchtrack simulate --out OUT`: 10 sequences per shape of 450 frames, 64×64,
    /// realistic world, seed 0.
    pub fn new(out: impl Into<PathBuf>) -> Self {
        SimulateArgs {
            shape: ShapeChoice::All,
            sequences: 10,
            seed: 0,
            out: out.into(),
            force: false,
            steps: 450,
            image_size: ImageSize(64, 64),
            substeps: 10,
            split_rule: SplitRule::default().label(),
            world: WorldChoice::Realistic,
            world_level: None,
            quiet: false,
        }
    }
}

impl FeaturesArgs {
    /// `touchtrack train features --data DATA --out OUT`: the fast preset, one keypoint.
    pub fn new(data: impl Into<PathBuf>, out: impl Into<PathBuf>) -> Self {
        FeaturesArgs {
            data: data.into(),
            dataset: DataOptions::default(),
            out: out.into(),
            force: false,
            preset: Preset::Fast,
            epochs: None,
            keypoints: 1,
            max_per_sequence: 0,
            concentration: None,
            seed: 0,
            json: false,
            data_as_recorded: None,
        }
    }
}

impl TransformArgs {
    /// `touchtrack train transform --data DATA --features F --out OUT`: linear, β-NLL,
    /// 40 epochs.
    pub fn new(data: impl Into<PathBuf>, features: FeatureChoice, out: impl Into<PathBuf>) -> Self {
        TransformArgs {
            data: data.into(),
            dataset: DataOptions::default(),
            pairs: None,
            angle: AngleChoice::Atan2,
            features,
            model: ModelChoice::Linear,
            feature_model: None,
            out: out.into(),
            force: false,
            epochs: 40,
            seed: 0,
            loss_weights: LossWeights([1.0; 4]),
            loss: LossChoice::BetaNll,
            class_free: false,
            json: false,
        }
    }
}

impl RunOptions {
    /// The options of `touchtrack track`/`eval --data DATA`: the test split, the default
    /// tracker.
    pub fn new(data: impl Into<PathBuf>) -> Self {
        let check = TactileConsistency::default();
        RunOptions {
            data: data.into(),
            dataset: DataOptions::default(),
            protocol: None,
            compose_steps: 450,
            compose_sequences: 50,
            seed: 0,
            allow_overlap: false,
            sensor_noise: None,
            model: None,
            params: None,
            split: Split::Test,
            max_sequences: 0,
            tactile: TactileFactor::Auto,
            tactile_sigma: SigmaChoice::Auto,
            sigma_scale: DEFAULT_SIGMA_SCALE,
            relin_threshold: 0.1,
            relin_skip: 1,
            json: false,
            force: false,
            fixed_lag: None,
            full_smoothing: false,
            general_path: false,
            physics: GelPhysics::Sliding,
            class_source: ClassSourceName::Image,
            friction: None,
            robust: RobustChoice::None,
            gel_contact: true,
            first_contact_push: true,
            tactile_check_deg: check.threshold.to_degrees(),
            tactile_check_inflation: check.inflation,
            final_paths: None,
            skip_frame_timing: false,
            friction_fit: FrictionFit::default(),
        }
    }
}

impl EvalArgs {
    /// `touchtrack eval --data DATA --out OUT`: every mode the model allows.
    pub fn new(data: impl Into<PathBuf>, out: impl Into<PathBuf>) -> Self {
        EvalArgs {
            run: RunOptions::new(data),
            modes: Vec::new(),
            out: out.into(),
            mcap: false,
        }
    }
}

impl Default for LogEstimatorFlags {
    /// `track-log`'s estimator with no flag given.
    fn default() -> Self {
        LogEstimatorFlags {
            contact: ContactChoice::Auto,
            physics: PhysicsChoice::Measured,
            force_direction_sigma: DEFAULT_FORCE_DIRECTION_SIGMA,
            friction_cone: 0.0,
            force_friction: DEFAULT_FORCE_FRICTION,
            force_friction_sigma: touchtrack_track::pushlog::DEFAULT_FORCE_FRICTION_LOG_SIGMA,
            sdf_sigma: DEFAULT_SDF_SIGMA,
            friction: DEFAULT_PROBE_FRICTION,
            robust: RobustChoice::None,
            relin_threshold: None,
            quasi_static_sigma: DEFAULT_QS_PER_SECOND,
            limit_surface: LimitSurfaceChoice::EstimatedExact,
            params: None,
            allow_overlap: false,
        }
    }
}

impl LogEstimatorFlags {
    /// The flags set away from `track-log`'s defaults, by name (a gel fit refuses them rather
    /// than ignore them).
    pub fn given(&self) -> Vec<&'static str> {
        let d = LogEstimatorFlags::default();
        let given = [
            (self.contact != d.contact, "--contact"),
            (self.physics != d.physics, "--physics"),
            (
                self.force_direction_sigma != d.force_direction_sigma,
                "--force-direction-sigma",
            ),
            (self.friction_cone != d.friction_cone, "--friction-cone"),
            (self.force_friction != d.force_friction, "--force-friction"),
            (
                self.force_friction_sigma != d.force_friction_sigma,
                "--force-friction-sigma",
            ),
            (self.sdf_sigma != d.sdf_sigma, "--sdf-sigma"),
            (self.friction != d.friction, "--friction"),
            (self.robust != d.robust, "--robust"),
            (
                self.relin_threshold != d.relin_threshold,
                "--relin-threshold",
            ),
            (
                self.quasi_static_sigma != d.quasi_static_sigma,
                "--quasi-static-sigma",
            ),
            (self.limit_surface != d.limit_surface, "--limit-surface"),
            (self.params != d.params, "--params"),
            (self.allow_overlap != d.allow_overlap, "--allow-overlap"),
        ];
        named_flags(&given)
    }
}

/// The names of the flags that are on, of `(on, name)` pairs.
pub fn named_flags(flags: &[(bool, &'static str)]) -> Vec<&'static str> {
    flags
        .iter()
        .filter(|(on, _)| *on)
        .map(|(_, name)| *name)
        .collect()
}

impl FitArgs {
    /// `touchtrack fit --data DATA --out OUT` (add `model` for the tactile temperature).
    pub fn on_dataset(data: impl Into<PathBuf>, out: impl Into<PathBuf>) -> Self {
        FitArgs {
            data: Some(data.into()),
            model: None,
            gel_physics: GelPhysics::Sliding,
            max_sequences: 0,
            logs: Vec::new(),
            validation: Vec::new(),
            object: ObjectFlags::default(),
            estimator: LogEstimatorFlags::default(),
            recording: RecordingFlags::default(),
            calib: None,
            layout: None,
            contact_class: None,
            split_rule: touchtrack_data::SplitRule::default().label(),
            objective: ObjectiveChoice::LogRmse,
            method: FitMethod::Auto,
            recalibrate_marginals: true,
            max_rounds: touchtrack_track::params::SearchSettings::default().max_rounds,
            out: out.into(),
            force: false,
            json: false,
            final_data: None,
        }
    }
}

impl FitArgs {
    /// `touchtrack fit --logs LOG… --out OUT` (the last ⌈n/4⌉ validating).
    pub fn on_logs(logs: Vec<PathBuf>, out: impl Into<PathBuf>) -> Self {
        FitArgs {
            data: None,
            logs,
            ..FitArgs::on_dataset(PathBuf::new(), out)
        }
    }
}

impl TrackLogArgs {
    /// `touchtrack track-log LOG… --out OUT --quiet`: the default estimator, the logs' own
    /// objects.
    pub fn new(logs: Vec<PathBuf>, out: impl Into<PathBuf>) -> Self {
        TrackLogArgs {
            logs,
            out: out.into(),
            recording: RecordingFlags::default(),
            mcap: false,
            calib: None,
            json: false,
            force: false,
            object: ObjectFlags::default(),
            estimator: LogEstimatorFlags::default(),
            initial_pose: None,
            quiet: true,
        }
    }
}

impl SolveArgs {
    /// `touchtrack solve FILE`: batch Levenberg–Marquardt, no output file.
    pub fn new(file: impl Into<PathBuf>) -> Self {
        SolveArgs {
            file: file.into(),
            method: Method::Lm,
            max_iters: 100,
            rel_tol: 1e-5,
            abs_tol: 1e-5,
            relin_threshold: 0.01,
            relin_skip: 1,
            wildfire: 0.001,
            refine: 10,
            out: None,
            force: false,
            json: false,
        }
    }
}

impl ImportGelArgs {
    /// `touchtrack import-gel RECORDINGS --topics T --shape S --size X --out OUT`.
    pub fn new(
        recordings: Vec<PathBuf>,
        topics: impl Into<String>,
        shape: ShapeName,
        size: impl Into<String>,
        out: impl Into<PathBuf>,
    ) -> Self {
        ImportGelArgs {
            recordings,
            topics: topics.into(),
            shape,
            size: size.into(),
            contact_class: None,
            sensor_noise: vec![1e-5, 1e-5],
            contact_threshold: 0.01,
            out: out.into(),
            force: false,
            json: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::commands::args_with;

    /// `new` equals the command line with only the required flags.
    fn same<T: std::fmt::Debug + clap::Args>(built: T, argv: &[&str]) {
        let parsed: T = args_with(argv).expect("the required flags parse");
        assert_eq!(format!("{built:?}"), format!("{parsed:?}"), "{argv:?}");
    }

    #[test]
    fn every_config_has_the_command_lines_defaults() {
        same(SimulateArgs::new("o"), &["--out", "o"]);
        same(FeaturesArgs::new("d", "o"), &["--data", "d", "--out", "o"]);
        same(
            TransformArgs::new("d", FeatureChoice::Ellipse, "o"),
            &["--data", "d", "--features", "ellipse", "--out", "o"],
        );
        same(RunOptions::new("d"), &["--data", "d"]);
        same(EvalArgs::new("d", "o"), &["--data", "d", "--out", "o"]);
        same(
            FitArgs::on_dataset("d", "o"),
            &["--data", "d", "--out", "o"],
        );
        same(SolveArgs::new("f.g2o"), &["f.g2o"]);
        same(
            ImportGelArgs::new(
                vec!["r.bag".into()],
                "image=/i",
                ShapeName::Disc,
                "0.05",
                "o",
            ),
            &[
                "r.bag", "--topics", "image=/i", "--shape", "disc", "--size", "0.05", "--out", "o",
            ],
        );
    }
}
