//! What a transform network is: its features, class conditioning, uncertainty head and
//! input statistics ([`TransformConfig`]), and the domain its training images came from.

use crate::data::PairOptions;
use serde::{Deserialize, Serialize};
use touchtrack_data::{ContactClass, Provenance};

/// Which image features feed the network.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FeatureType {
    /// Learned keypoints of the auto-encoder.
    Keypoint,
    /// Engineered ellipse features.
    Ellipse,
}

/// Linear or with hidden ReLU layers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", tag = "type")]
pub enum TransformModel {
    /// One linear layer.
    Linear,
    /// Hidden ReLU layers of these widths, then a linear output.
    Nonlinear {
        /// Hidden widths.
        hidden: Vec<usize>,
    },
}

/// Architecture, normalisation and training settings of a transform network.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TransformConfig {
    /// Feature type.
    pub feature_type: FeatureType,
    /// Feature dimension per image.
    pub feature_dim: usize,
    /// Model.
    pub model: TransformModel,
    /// Feature mean (training set), for normalisation.
    pub feature_mean: Vec<f64>,
    /// Feature std (training set).
    pub feature_std: Vec<f64>,
    /// Loss weights of `[tx, ty, cos θ, sin θ]`. Translations are in metres, so their errors
    /// are small; the default weighs every component equally.
    pub loss_weights: [f64; 4],
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Epochs.
    pub epochs: usize,
    /// Pairs per epoch (sampled from all training pairs).
    pub pairs_per_epoch: usize,
    /// Batch size.
    pub batch: usize,
    /// Seed.
    pub seed: u64,
    /// Class names in one-hot order.
    pub classes: Vec<String>,
    /// Mean training target `[tx, ty, cos θ, sin θ]` over both pair orders (the `const`
    /// baseline's prediction); set by [`TransformNet::train`].
    #[serde(default)]
    pub mean_target: Option<[f64; 4]>,
    /// RMS error `[tx, ty, θ]` of the network's `T_ij` on the validation pairs (m, m, rad):
    /// the tactile factor's measured noise.
    #[serde(default)]
    pub residual_sigma: Option<[f64; 3]>,
    /// The same for the `const` prediction (the mean training target).
    #[serde(default)]
    pub const_residual_sigma: Option<[f64; 3]>,
    /// [`Self::residual_sigma`] per contact class (one-hot order); `None` for a class without
    /// validation pairs.
    #[serde(default)]
    pub residual_sigma_by_class: Vec<Option<[f64; 3]>>,
    /// [`Self::const_residual_sigma`] per contact class.
    #[serde(default)]
    pub const_residual_sigma_by_class: Vec<Option<[f64; 3]>>,
    /// Read the measured rotation as θ = asin(ŝ), as the paper's estimator does with its
    /// sin-only nets; θ = atan2(ŝ, ĉ) otherwise.
    #[serde(default)]
    pub angle_from_sin: bool,
    /// The training pairs it was fitted on.
    #[serde(default)]
    pub pairs: Option<PairOptions>,
    /// What it was trained and calibrated on (the overlap check of `eval` and `track`).
    #[serde(default)]
    pub provenance: Option<Provenance>,
    /// The per-pair uncertainty head, when the network has one.
    #[serde(default)]
    pub uncertainty: Option<Uncertainty>,
    /// The one-hot contact class multiplies the input (the paper's); class-free otherwise: the
    /// image alone decides, and any two images of one contact episode make a pair.
    #[serde(default = "class_conditioned_default")]
    pub class_conditioned: bool,
    /// What it was trained on (shapes, classes, image size): `eval` and `track` warn when
    /// used outside it, and refuse another image size.
    #[serde(default)]
    pub domain: Option<ModelDomain>,
    /// Checksum of its feature extractor's files (`features/config.json` then
    /// `features/model.safetensors`), so a swapped auto-encoder is refused.
    #[serde(default)]
    pub features_fnv1a64: Option<String>,
    /// The contact class from a frame's features, where validation chose one (tracking then
    /// needs no class label).
    #[serde(default)]
    pub class_from_image: Option<crate::class_from_image::ImageClassifier>,
    /// Where the contact sits on the gel, read from one image's features (fitted on the
    /// train split, its σ on the validation split; `None`: not fitted).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gel_contact: Option<crate::gel_contact::GelContactReadout>,
}

/// The data a tactile model was trained on, to check later inputs against.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelDomain {
    /// Shapes of the training recordings (`disc`, `rect`, `ellip`).
    pub shapes: Vec<String>,
    /// Contact classes with training pairs (an untrained class's outputs mean nothing).
    pub classes: Vec<String>,
    /// Tactile image size `[width, height]`.
    pub image_size: [u32; 2],
    /// Mean colour `[r, g, b]` (0–255) of the training recordings' contact-free backgrounds
    /// (the sensor's gel and lighting).
    #[serde(default)]
    pub background_rgb: Option<[f32; 3]>,
}

/// How far (0–255, any channel) a recording's background colour may be from the training
/// data's before `eval` warns that the sensor differs.
pub const BACKGROUND_TOLERANCE: f32 = 30.0;

pub(super) fn class_conditioned_default() -> bool {
    true
}

/// The uncertainty head of a transform network: it predicts `log σ²` of `[tx, ty, θ]` per pair.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Uncertainty {
    /// β of the β-NLL: 0 is the plain Gaussian NLL, 1 gives the mean MSE-like gradients.
    pub beta: f64,
    /// Scales of `[tx, ty, θ]` (the std of the training targets): the network's translation
    /// and log-variance outputs are in these units, so they are O(1); set by training.
    pub scale: [f64; 3],
    /// Validation temperature per component: the σ multiplier that makes the validation
    /// coverage Gaussian ([`crate::calibration::fit_temperature`]); set by calibration.
    #[serde(default)]
    pub temperature: Option<[f64; 3]>,
    /// The same per contact class (one-hot order; `None`: the overall one), for a
    /// class-conditioned network: the head's σ level is learnt on training pairs, and how far
    /// validation errors exceed it differs by class.
    #[serde(default)]
    pub temperature_by_class: Vec<Option<[f64; 3]>>,
    /// Correlation ρ, per component, of the whitened validation errors of pairs that share
    /// their later image ([`crate::calibration::shared_image_correlation`]); set by
    /// calibration. The tracker inflates each factor's variance by `1 + (n − 1) ρ` for the n
    /// factors of one step.
    #[serde(default)]
    pub shared_image_correlation: Option<[f64; 3]>,
    /// The episode design effect per contact class (one-hot order; `None`: too few pairs)
    /// and component ([`crate::calibration::episode_design_effect`]), on the validation
    /// pairs; set by calibration. The tracker inflates each factor's variance by it: errors
    /// that persist through an episode (a corner's unobservable pivot, a world the simulator
    /// did not model) cannot be averaged away by more factors.
    #[serde(default)]
    pub design_effect_by_class: Vec<Option<[f64; 3]>>,
    /// The same over every class (a class-free network's).
    #[serde(default)]
    pub design_effect: Option<[f64; 3]>,
}

impl Uncertainty {
    /// The default head: β = 0.5, unit scales until training sets them.
    pub fn new() -> Self {
        Self {
            beta: 0.5,
            scale: [1.0; 3],
            temperature: None,
            temperature_by_class: Vec::new(),
            shared_image_correlation: None,
            design_effect_by_class: Vec::new(),
            design_effect: None,
        }
    }

    pub(super) fn validate(&self) -> Result<(), String> {
        let positive = |v: &[f64]| v.iter().all(|x| x.is_finite() && *x > 0.0);
        if !(0.0..=1.0).contains(&self.beta) {
            return Err(format!("uncertainty.beta {} is not in [0, 1]", self.beta));
        }
        if !positive(&self.scale) {
            return Err("uncertainty.scale must be finite and > 0".into());
        }
        // The overall value and every per-class one must pass `ok`.
        let all_ok =
            |one: &Option<[f64; 3]>, per_class: &[Option<[f64; 3]>], ok: &dyn Fn(f64) -> bool| {
                std::iter::once(one)
                    .chain(per_class)
                    .flatten()
                    .all(|v| v.iter().all(|x| x.is_finite() && ok(*x)))
            };
        if !all_ok(&self.temperature, &self.temperature_by_class, &|x| x > 0.0) {
            return Err("uncertainty.temperature must be finite and > 0".into());
        }
        if !all_ok(&self.design_effect, &self.design_effect_by_class, &|x| {
            x >= 1.0
        }) {
            return Err("uncertainty.design_effect must be finite and ≥ 1".into());
        }
        if !self.temperature_by_class.is_empty()
            && self.temperature_by_class.len() != ContactClass::ALL.len()
        {
            return Err(format!(
                "uncertainty.temperature_by_class has {} entries for {} classes",
                self.temperature_by_class.len(),
                ContactClass::ALL.len()
            ));
        }
        if self
            .shared_image_correlation
            .is_some_and(|r| !r.iter().all(|v| (0.0..=1.0).contains(v)))
        {
            return Err("uncertainty.shared_image_correlation must be in [0, 1]".into());
        }
        Ok(())
    }
}

impl Default for Uncertainty {
    fn default() -> Self {
        Self::new()
    }
}

/// Log-variance outputs are clamped to this range (in the head's units) so that one bad batch
/// cannot send a σ to zero or infinity.
pub(super) const LOG_VARIANCE_RANGE: (f32, f32) = (-16.0, 8.0);

impl TransformConfig {
    /// Defaults for a feature type, model and feature statistics.
    pub fn new(
        feature_type: FeatureType,
        model: TransformModel,
        feature_mean: Vec<f64>,
        feature_std: Vec<f64>,
    ) -> Self {
        Self {
            feature_type,
            feature_dim: feature_mean.len(),
            model,
            feature_mean,
            feature_std,
            loss_weights: [1.0, 1.0, 1.0, 1.0],
            learning_rate: 3e-3,
            epochs: 40,
            pairs_per_epoch: 20_000,
            batch: 256,
            seed: 0,
            classes: ContactClass::ALL
                .iter()
                .map(|c| c.name().to_string())
                .collect(),
            mean_target: None,
            residual_sigma: None,
            const_residual_sigma: None,
            residual_sigma_by_class: Vec::new(),
            const_residual_sigma_by_class: Vec::new(),
            angle_from_sin: false,
            pairs: None,
            provenance: None,
            uncertainty: None,
            class_conditioned: true,
            domain: None,
            features_fnv1a64: None,
            class_from_image: None,
            gel_contact: None,
        }
    }

    /// Checks every field a loaded model depends on; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        let positive = |v: &[f64]| v.iter().all(|x| x.is_finite() && *x > 0.0);
        if self.feature_dim == 0 || self.feature_dim > 1024 {
            return Err(format!(
                "feature_dim {} is out of range (1 to 1024)",
                self.feature_dim
            ));
        }
        if self.feature_type == FeatureType::Keypoint && !self.feature_dim.is_multiple_of(2) {
            return Err(format!(
                "feature_dim {} is odd: keypoint features are (x, y) pairs",
                self.feature_dim
            ));
        }
        for (name, v) in [
            ("feature_mean", &self.feature_mean),
            ("feature_std", &self.feature_std),
        ] {
            if v.len() != self.feature_dim {
                return Err(format!(
                    "{name} has {} values, feature_dim is {}",
                    v.len(),
                    self.feature_dim
                ));
            }
        }
        if !finite(&self.feature_mean) {
            return Err("feature_mean has a non-finite value".into());
        }
        if !positive(&self.feature_std) {
            return Err("feature_std must be finite and > 0 (bad feature normalisation)".into());
        }
        let expected: Vec<&str> = ContactClass::ALL.iter().map(|c| c.name()).collect();
        if self.classes != expected {
            return Err(format!(
                "classes are {:?}; this build's one-hot order is {expected:?}",
                self.classes
            ));
        }
        if !self.loss_weights.iter().all(|w| w.is_finite() && *w >= 0.0) {
            return Err("loss_weights must be finite and ≥ 0".into());
        }
        if self.mean_target.is_some_and(|t| !finite(&t)) {
            return Err("mean_target has a non-finite value".into());
        }
        for (name, s) in [
            ("residual_sigma", &self.residual_sigma),
            ("const_residual_sigma", &self.const_residual_sigma),
        ] {
            if s.is_some_and(|s| !positive(&s)) {
                return Err(format!(
                    "{name} must be finite and > 0 (it becomes the tactile factor's σ)"
                ));
            }
        }
        for (name, v) in [
            ("residual_sigma_by_class", &self.residual_sigma_by_class),
            (
                "const_residual_sigma_by_class",
                &self.const_residual_sigma_by_class,
            ),
        ] {
            if !v.is_empty() && v.len() != self.classes.len() {
                return Err(format!(
                    "{name} has {} entries for {} classes",
                    v.len(),
                    self.classes.len()
                ));
            }
            if let Some(i) = v.iter().position(|s| s.is_some_and(|s| !positive(&s))) {
                return Err(format!("{name}[{i}] must be finite and > 0"));
            }
        }
        if let TransformModel::Nonlinear { hidden } = &self.model {
            if hidden.is_empty() || hidden.iter().any(|&h| h == 0 || h > 4096) {
                return Err(format!(
                    "hidden layer sizes {hidden:?} are out of range (1 to 4096)"
                ));
            }
        }
        if let Some(u) = &self.uncertainty {
            u.validate()?;
        }
        Ok(())
    }

    pub(super) fn input_dim(&self) -> usize {
        (2 * self.feature_dim + 1) * self.one_hot_width()
    }

    pub(super) fn one_hot_width(&self) -> usize {
        if self.class_conditioned {
            ContactClass::ALL.len()
        } else {
            1
        }
    }

    pub(super) fn output_dim(&self) -> usize {
        if self.uncertainty.is_some() {
            7
        } else {
            4
        }
    }
}

/// Mean and std (floored) of feature vectors.
pub fn feature_stats(features: &[Vec<f64>]) -> (Vec<f64>, Vec<f64>) {
    let d = features.first().map(|f| f.len()).unwrap_or(0);
    let n = features.len().max(1) as f64;
    let mean: Vec<f64> = (0..d)
        .map(|k| features.iter().map(|f| f[k]).sum::<f64>() / n)
        .collect();
    let std: Vec<f64> = (0..d)
        .map(|k| {
            (features
                .iter()
                .map(|f| (f[k] - mean[k]).powi(2))
                .sum::<f64>()
                / n)
                .sqrt()
                .max(1e-6)
        })
        .collect();
    (mean, std)
}
