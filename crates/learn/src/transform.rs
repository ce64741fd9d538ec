//! Transform prediction networks (docs/design.md §5): normalised features of images i and j, outer product
//! with the one-hot class (or not: class-free), → `[tx, ty, cos θ, sin θ]` of `T_ij`, trained
//! with a symmetric loss over (i, j) and (j, i). With an [`Uncertainty`] head the network also
//! predicts a per-pair log-variance of `[tx, ty, θ]` and trains on a β-NLL (Seitzer et al.,
//! ICLR 2022): the Gaussian NLL weighted by the detached σ^{2β}, so the mean keeps learning
//! where the variance is large.

use crate::calibration::{
    calibration, episode_design_effect, fit_temperature, shared_image_correlation, Calibration,
    PairError,
};
use crate::checkpoint;
use crate::data::PairOptions;
use crate::LearnError;
use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{Linear, Optimizer, VarBuilder, VarMap};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;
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

fn class_conditioned_default() -> bool {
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

    fn validate(&self) -> Result<(), String> {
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
const LOG_VARIANCE_RANGE: (f32, f32) = (-16.0, 8.0);

/// A network's prediction for one pair.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prediction {
    /// `[tx, ty, cos θ, sin θ]` of `T_ij` (m, m, –, –).
    pub mean: [f64; 4],
    /// σ of `[tx, ty, θ]` (m, m, rad), with the validation temperature, when the network has an
    /// uncertainty head.
    pub sigma: Option<[f64; 3]>,
}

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

    fn input_dim(&self) -> usize {
        (2 * self.feature_dim + 1) * self.one_hot_width()
    }

    fn one_hot_width(&self) -> usize {
        if self.class_conditioned {
            ContactClass::ALL.len()
        } else {
            1
        }
    }

    fn output_dim(&self) -> usize {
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

/// A training / validation example: features of i and j, class, target `T_ij`.
#[derive(Clone, Debug)]
pub struct PairExample {
    /// Features of image i.
    pub fi: Vec<f64>,
    /// Features of image j.
    pub fj: Vec<f64>,
    /// Contact class (of image i).
    pub class: ContactClass,
    /// `[tx, ty, cos θ, sin θ]` of `T_ij`.
    pub target: [f32; 4],
    /// Index of the pair's later image (the image the pairs of one tracker step share).
    pub shared_image: usize,
    /// Which contact episode the pair lies in.
    pub episode: usize,
}

impl PairExample {
    /// The reversed pair (j, i) with target `T_ji = T_ij⁻¹`.
    pub fn reversed(&self) -> PairExample {
        let [tx, ty, c, s] = self.target;
        // T⁻¹ = (−Rᵀt, −θ).
        let (ix, iy) = (-(c * tx + s * ty), -(-s * tx + c * ty));
        PairExample {
            fi: self.fj.clone(),
            fj: self.fi.clone(),
            class: self.class,
            target: [ix, iy, c, -s],
            shared_image: self.shared_image,
            episode: self.episode,
        }
    }
}

/// The network.
pub struct TransformNet {
    /// Its configuration.
    pub config: TransformConfig,
    varmap: VarMap,
    layers: Vec<Linear>,
}

impl TransformNet {
    /// A network with seeded initial weights.
    pub fn new(config: TransformConfig) -> Result<Self, LearnError> {
        if config.feature_dim == 0
            || config.feature_std.len() != config.feature_dim
            || config
                .feature_std
                .iter()
                .any(|s| !(s.is_finite() && *s > 0.0))
        {
            return Err(LearnError::Invalid(
                "transform network: bad feature normalisation".into(),
            ));
        }
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let mut dims = vec![config.input_dim()];
        if let TransformModel::Nonlinear { hidden } = &config.model {
            dims.extend(hidden);
        }
        dims.push(config.output_dim());
        let layers = dims
            .windows(2)
            .enumerate()
            .map(|(i, w)| candle_nn::linear(w[0], w[1], vb.pp(format!("fc{i}"))))
            .collect::<candle_core::Result<Vec<_>>>()?;
        checkpoint::seeded_init(&varmap, config.seed)?;
        Ok(Self {
            config,
            varmap,
            layers,
        })
    }

    /// The input vector: `concat(z_i, z_j, 1) ⊗ onehot(class)`.
    pub fn input(&self, fi: &[f64], fj: &[f64], class: ContactClass) -> Vec<f32> {
        let c = &self.config;
        let z: Vec<f64> = fi
            .iter()
            .chain(fj)
            .enumerate()
            .map(|(k, v)| {
                (v - c.feature_mean[k % c.feature_dim]) / c.feature_std[k % c.feature_dim]
            })
            .chain(std::iter::once(1.0))
            .collect();
        let width = c.one_hot_width();
        let ci = if c.class_conditioned {
            class.index()
        } else {
            0
        };
        let mut x = vec![0f32; c.input_dim()];
        for (k, v) in z.iter().enumerate() {
            x[k * width + ci] = *v as f32;
        }
        x
    }

    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let mut h = x.clone();
        for (i, l) in self.layers.iter().enumerate() {
            h = l.forward(&h)?;
            if i + 1 < self.layers.len() {
                h = h.relu()?;
            }
        }
        Ok(h)
    }

    fn tensors(&self, ex: &[&PairExample]) -> candle_core::Result<(Tensor, Tensor)> {
        let x: Vec<f32> = ex
            .iter()
            .flat_map(|e| self.input(&e.fi, &e.fj, e.class))
            .collect();
        let y: Vec<f32> = ex.iter().flat_map(|e| e.target).collect();
        Ok((
            Tensor::from_vec(x, (ex.len(), self.config.input_dim()), &Device::Cpu)?,
            Tensor::from_vec(y, (ex.len(), 4), &Device::Cpu)?,
        ))
    }

    /// Predictions `[tx, ty, cos θ, sin θ]`.
    pub fn predict(
        &self,
        fi: &[f64],
        fj: &[f64],
        class: ContactClass,
    ) -> Result<[f64; 4], LearnError> {
        Ok(self.predict_with_sigma(fi, fj, class)?.mean)
    }

    /// The prediction with its σ, when the network has an uncertainty head.
    pub fn predict_with_sigma(
        &self,
        fi: &[f64],
        fj: &[f64],
        class: ContactClass,
    ) -> Result<Prediction, LearnError> {
        let x = Tensor::from_vec(
            self.input(fi, fj, class),
            (1, self.config.input_dim()),
            &Device::Cpu,
        )?;
        let y: Vec<Vec<f32>> = self.forward(&x)?.to_vec2()?;
        Ok(self.prediction_of(&y[0], class))
    }

    /// Predictions for a batch of pairs (in chunks).
    pub fn predict_batch(&self, ex: &[&PairExample]) -> Result<Vec<Prediction>, LearnError> {
        let mut out = Vec::with_capacity(ex.len());
        for chunk in ex.chunks(1024) {
            let (x, _) = self.tensors(chunk)?;
            let y: Vec<Vec<f32>> = self.forward(&x)?.to_vec2()?;
            out.extend(
                y.iter()
                    .zip(chunk)
                    .map(|(row, e)| self.prediction_of(row, e.class)),
            );
        }
        Ok(out)
    }

    /// Every pair of `pairs` in both orders (see [`both_orders`]) with its prediction.
    fn predict_both_orders(
        &self,
        pairs: &[PairExample],
    ) -> Result<(Vec<PairExample>, Vec<Prediction>), LearnError> {
        let all = both_orders(pairs);
        let refs: Vec<&PairExample> = all.iter().collect();
        let p = self.predict_batch(&refs)?;
        Ok((all, p))
    }

    /// A prediction from one row of raw network outputs.
    fn prediction_of(&self, row: &[f32], class: ContactClass) -> Prediction {
        let r = |k: usize| row[k] as f64;
        match &self.config.uncertainty {
            None => Prediction {
                mean: [r(0), r(1), r(2), r(3)],
                sigma: None,
            },
            Some(u) => {
                let by_class = self
                    .config
                    .class_conditioned
                    .then(|| u.temperature_by_class.get(class.index()).copied().flatten())
                    .flatten();
                let t = by_class.or(u.temperature).unwrap_or([1.0; 3]);
                let (lo, hi) = LOG_VARIANCE_RANGE;
                let sigma = std::array::from_fn(|k| {
                    u.scale[k] * (0.5 * r(4 + k).clamp(lo as f64, hi as f64)).exp() * t[k]
                });
                Prediction {
                    mean: [r(0) * u.scale[0], r(1) * u.scale[1], r(2), r(3)],
                    sigma: Some(sigma),
                }
            }
        }
    }

    /// The predicted relative rotation: θ = atan2(ŝ, ĉ), or asin(ŝ) for a model whose config
    /// says [`TransformConfig::angle_from_sin`].
    pub fn predict_angle(
        &self,
        fi: &[f64],
        fj: &[f64],
        class: ContactClass,
    ) -> Result<f64, LearnError> {
        let p = self.predict(fi, fj, class)?;
        Ok(self.angle_of(&p))
    }

    /// The rotation this model reads from a prediction `[tx, ty, ĉ, ŝ]`.
    pub fn angle_of(&self, p: &[f64; 4]) -> f64 {
        if self.config.angle_from_sin {
            p[3].clamp(-1.0, 1.0).asin()
        } else {
            p[3].atan2(p[2])
        }
    }

    /// The paper's validation metric: 0.5 × the mean of (ŝ − sin θ)² over both orders of each
    /// pair (what its loss is under its config, loss weights `[0, 0, 0, 1]`).
    pub fn validation_paper_metric(&self, val: &[PairExample]) -> Result<f64, LearnError> {
        let (all, p) = self.predict_both_orders(val)?;
        let total: f64 = p
            .iter()
            .zip(&all)
            .map(|(p, e)| (p.mean[3] - e.target[3] as f64).powi(2))
            .sum();
        Ok(0.5 * total / all.len().max(1) as f64)
    }

    /// Trains with the symmetric loss on `train` (each pair is used in both orders): the
    /// weighted MSE of `[tx, ty, cos θ, sin θ]`, or with an uncertainty head the β-NLL of
    /// `[tx, ty, θ]` plus the weighted MSE of `[cos θ, sin θ]` (which keeps their norm near 1).
    pub fn train(
        &mut self,
        train: &[PairExample],
        mut progress: impl FnMut(usize, f64),
    ) -> Result<Vec<f64>, LearnError> {
        if train.is_empty() {
            return Err(LearnError::Invalid("no training pairs".into()));
        }
        let w = Tensor::from_vec(
            self.config.loss_weights.map(|v| v as f32).to_vec(),
            (1, 4),
            &Device::Cpu,
        )?;
        let mut opt = checkpoint::adam(&self.varmap, self.config.learning_rate)?;
        crate::allocator::keep_freed_buffers();
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.seed ^ 0x7EA1);
        let reversed: Vec<PairExample> = train.iter().map(|e| e.reversed()).collect();
        self.config.mean_target = Some(mean_target(train));
        if let Some(u) = &mut self.config.uncertainty {
            u.scale = target_scale(train);
        }
        let mut idx: Vec<usize> = (0..train.len()).collect();
        let mut losses = Vec::new();
        for epoch in 0..self.config.epochs {
            idx.shuffle(&mut rng);
            let take = self.config.pairs_per_epoch.min(idx.len());
            let mut running = 0.0;
            for (s, chunk) in idx[..take].chunks(self.config.batch).enumerate() {
                let ex: Vec<&PairExample> = chunk
                    .iter()
                    .flat_map(|&i| [&train[i], &reversed[i]])
                    .collect();
                let (x, y) = self.tensors(&ex)?;
                let out = self.forward(&x)?;
                let loss = match &self.config.uncertainty {
                    None => (out - y)?.sqr()?.broadcast_mul(&w)?.mean_all()?,
                    Some(u) => beta_nll_loss(&out, &y, u, &w)?,
                };
                opt.backward_step(&loss)?;
                let l = loss.to_scalar::<f32>()? as f64;
                running = if s == 0 { l } else { 0.9 * running + 0.1 * l };
            }
            progress(epoch, running);
            losses.push(running);
        }
        Ok(losses)
    }

    /// Validation MSE: the mean over both orders of each pair and over the four components.
    pub fn validation_mse(&self, val: &[PairExample]) -> Result<f64, LearnError> {
        let (all, p) = self.predict_both_orders(val)?;
        let total: f64 = p
            .iter()
            .zip(&all)
            .map(|(p, e)| {
                (0..4)
                    .map(|k| (p.mean[k] - e.target[k] as f64).powi(2))
                    .sum::<f64>()
            })
            .sum();
        Ok(total / (4 * all.len()).max(1) as f64)
    }

    /// Errors `[tx, ty, θ]` of every pair of `val` in both orders, with the σ the model reports
    /// for it: its uncertainty head's, else its validation RMS for the pair's class (the
    /// homoscedastic σ it was calibrated with), else NaN.
    pub fn pair_errors(&self, val: &[PairExample]) -> Result<Vec<PairError>, LearnError> {
        Ok(self.pair_errors_with_pairs(val)?.0)
    }

    /// [`Self::pair_errors`] and the pairs in both orders they belong to.
    fn pair_errors_with_pairs(
        &self,
        val: &[PairExample],
    ) -> Result<(Vec<PairError>, Vec<PairExample>), LearnError> {
        let (all, p) = self.predict_both_orders(val)?;
        let c = &self.config;
        let errors = p
            .iter()
            .zip(&all)
            .enumerate()
            .map(|(n, (p, e))| {
                let t = e.target.map(|v| v as f64);
                let angle =
                    touchtrack_geometry::wrap_angle(self.angle_of(&p.mean) - t[3].atan2(t[2]));
                let homoscedastic = c
                    .residual_sigma_by_class
                    .get(e.class.index())
                    .copied()
                    .flatten()
                    .or(c.residual_sigma);
                PairError {
                    error: [p.mean[0] - t[0], p.mean[1] - t[1], angle],
                    sigma: p.sigma.or(homoscedastic).unwrap_or([f64::NAN; 3]),
                    shared_image: e.shared_image,
                    episode: e.episode,
                    forward: n < val.len(),
                }
            })
            .collect();
        Ok((errors, all))
    }

    /// RMS errors `[tx, ty, θ]` (angle wrapped) of the network and of the mean-target `const`
    /// prediction over both orders of `val`, overall and per class; records them in the
    /// config. A network with an uncertainty head also gets its validation temperature and the
    /// correlation of pairs sharing an image.
    pub fn calibrate(&mut self, val: &[PairExample]) -> Result<([f64; 3], [f64; 3]), LearnError> {
        if val.is_empty() {
            return Err(LearnError::Invalid(
                "no validation pairs to calibrate on".into(),
            ));
        }
        let mean = self.config.mean_target.unwrap_or([0.0, 0.0, 1.0, 0.0]);
        let const_angle = mean[3].atan2(mean[2]);
        let classes = ContactClass::ALL.len();
        // Sums of squares per class (last slot: all classes).
        let mut net = vec![[0.0f64; 3]; classes + 1];
        let mut cst = vec![[0.0f64; 3]; classes + 1];
        let mut count = vec![0usize; classes + 1];
        if let Some(u) = &mut self.config.uncertainty {
            u.temperature = None;
            u.temperature_by_class = Vec::new();
        }
        let (errors, all) = self.pair_errors_with_pairs(val)?;
        for (e, err) in all.iter().zip(&errors) {
            let t = e.target.map(|v| v as f64);
            let c = [
                mean[0] - t[0],
                mean[1] - t[1],
                touchtrack_geometry::wrap_angle(const_angle - t[3].atan2(t[2])),
            ];
            for slot in [e.class.index(), classes] {
                count[slot] += 1;
                for k in 0..3 {
                    net[slot][k] += err.error[k].powi(2);
                    cst[slot][k] += c[k].powi(2);
                }
            }
        }
        let rms = |v: &[f64; 3], n: usize| v.map(|x| (x / n as f64).sqrt());
        let by_class = |sums: &[[f64; 3]]| -> Vec<Option<[f64; 3]>> {
            (0..classes)
                .map(|c| (count[c] > 0).then(|| rms(&sums[c], count[c])))
                .collect()
        };
        let (net_all, cst_all) = (
            rms(&net[classes], count[classes]),
            rms(&cst[classes], count[classes]),
        );
        self.config.residual_sigma = Some(net_all);
        self.config.const_residual_sigma = Some(cst_all);
        self.config.residual_sigma_by_class = by_class(&net);
        self.config.const_residual_sigma_by_class = by_class(&cst);
        if self.config.uncertainty.is_some() {
            self.calibrate_uncertainty(&errors, &all);
        }
        Ok((net_all, cst_all))
    }

    /// The uncertainty head's calibration on the validation pairs' errors: the temperature
    /// overall and per class (where a class has enough pairs), the design effect of the
    /// episodes' shared errors and the correlation of pairs sharing an image.
    fn calibrate_uncertainty(&mut self, errors: &[PairError], all: &[PairExample]) {
        let temperature = fit_temperature(errors);
        let rho = shared_image_correlation(errors);
        let of_class = |c: ContactClass| -> Vec<PairError> {
            errors
                .iter()
                .zip(all)
                .filter(|(_, e)| e.class == c)
                .map(|(err, _)| *err)
                .collect()
        };
        // Fewer pairs than this say little about a class's tails.
        let enough = |e: &[PairError]| self.config.class_conditioned && e.len() >= 100;
        let mut by_class: Vec<Option<[f64; 3]>> = Vec::new();
        let mut design_by_class: Vec<Option<[f64; 3]>> = Vec::new();
        for c in ContactClass::ALL {
            let mut e = of_class(c);
            let t = enough(&e).then(|| fit_temperature(&e));
            if let Some(t) = t {
                // The design effect of the σ the tracker will use.
                for p in &mut e {
                    p.sigma = std::array::from_fn(|k| p.sigma[k] * t[k]);
                }
            }
            by_class.push(t);
            design_by_class.push(t.map(|_| episode_design_effect(&e)));
        }
        let scaled: Vec<PairError> = errors
            .iter()
            .map(|p| PairError {
                sigma: std::array::from_fn(|k| p.sigma[k] * temperature[k]),
                ..*p
            })
            .collect();
        let design = episode_design_effect(&scaled);
        if let Some(u) = &mut self.config.uncertainty {
            u.temperature = Some(temperature);
            u.temperature_by_class = by_class;
            u.design_effect_by_class = design_by_class;
            u.design_effect = Some(design);
            u.shared_image_correlation = Some(rho);
        }
    }

    /// The calibration of the σ this network reports on `pairs` (both orders).
    pub fn calibration(&self, pairs: &[PairExample]) -> Result<Option<Calibration>, LearnError> {
        Ok(calibration(&self.pair_errors(pairs)?))
    }

    /// Saves to a model folder, whole or not at all.
    pub fn save(&self, dir: &Path, overwrite: touchtrack_io::Overwrite) -> Result<(), LearnError> {
        checkpoint::save_folder(dir, overwrite, |d| self.save_into(d))
    }

    /// Writes the config and weights into `dir`, a folder being built.
    pub fn save_into(&self, dir: &Path) -> Result<(), LearnError> {
        let config =
            serde_json::json!({ "kind": "transform", "format_version": 1, "config": self.config });
        checkpoint::save_into(dir, &config, &self.varmap)
    }

    /// Loads from a model folder, checking the feature type when one is expected.
    pub fn load(dir: &Path, expect: Option<FeatureType>) -> Result<Self, LearnError> {
        let cfg = checkpoint::read_config(dir)?;
        let path = dir.join(checkpoint::CONFIG);
        if cfg.get("kind").and_then(|k| k.as_str()) != Some("transform") {
            return Err(LearnError::Model {
                path,
                problem: format!("not a transform network (kind {:?})", cfg.get("kind")),
            });
        }
        let config: TransformConfig =
            serde_json::from_value(cfg["config"].clone()).map_err(|e| LearnError::Model {
                path: path.clone(),
                problem: format!("bad config: {e}"),
            })?;
        config.validate().map_err(|problem| LearnError::Model {
            path: path.clone(),
            problem: format!("config.{problem}"),
        })?;
        if let Some(t) = expect {
            if t != config.feature_type {
                return Err(LearnError::Model {
                    path,
                    problem: format!(
                        "model is for {:?} features, but {t:?} features were asked for",
                        config.feature_type
                    ),
                });
            }
        }
        let net = Self::new(config)?;
        checkpoint::load_weights(dir, &net.varmap)?;
        Ok(net)
    }
}

/// The mean target over both orders of each pair.
pub fn mean_target(train: &[PairExample]) -> [f64; 4] {
    let all: Vec<[f32; 4]> = train
        .iter()
        .flat_map(|e| [e.target, e.reversed().target])
        .collect();
    let n = all.len().max(1) as f64;
    std::array::from_fn(|c| all.iter().map(|t| t[c] as f64).sum::<f64>() / n)
}

/// Validation MSE of the `const` baseline: always predict the mean training target.
pub fn const_baseline_mse(train: &[PairExample], val: &[PairExample]) -> f64 {
    let mean = mean_target(train);
    let vals: Vec<[f32; 4]> = val
        .iter()
        .flat_map(|e| [e.target, e.reversed().target])
        .collect();
    vals.iter()
        .map(|t| (0..4).map(|c| (t[c] as f64 - mean[c]).powi(2)).sum::<f64>())
        .sum::<f64>()
        / (4.0 * vals.len().max(1) as f64)
}

/// The paper's validation metric of the `const` baseline: 0.5 × mean (s̄ − sin θ)² over both
/// orders of `val`, s̄ the mean training target's sine (see
/// [`TransformNet::validation_paper_metric`]).
pub fn const_baseline_paper_metric(train: &[PairExample], val: &[PairExample]) -> f64 {
    let mean = mean_target(train);
    let sum: f64 = val
        .iter()
        .flat_map(|e| [e.target[3], e.reversed().target[3]])
        .map(|s| (mean[3] - s as f64).powi(2))
        .sum();
    0.5 * sum / (2 * val.len()).max(1) as f64
}

/// Every pair of `pairs` followed by every pair reversed.
fn both_orders(pairs: &[PairExample]) -> Vec<PairExample> {
    pairs
        .iter()
        .cloned()
        .chain(pairs.iter().map(PairExample::reversed))
        .collect()
}

/// The std of `[tx, ty, θ]` over both orders of `train` (floored): the uncertainty head's units.
fn target_scale(train: &[PairExample]) -> [f64; 3] {
    let all: Vec<[f64; 3]> = train
        .iter()
        .flat_map(|e| [e.target, e.reversed().target])
        .map(|t| [t[0] as f64, t[1] as f64, (t[3] as f64).atan2(t[2] as f64)])
        .collect();
    let n = all.len().max(1) as f64;
    std::array::from_fn(|k| {
        let mean = all.iter().map(|t| t[k]).sum::<f64>() / n;
        let var = all.iter().map(|t| (t[k] - mean).powi(2)).sum::<f64>() / n;
        var.sqrt().max(1e-6)
    })
}

/// The β-NLL of one batch: raw outputs `out` (B × 7: translation in the head's units, ĉ, ŝ,
/// log-variances), targets `y` (B × 4), loss weights `w` (1 × 4; those of ĉ, ŝ weigh their MSE).
/// The angle residual is 2 sin((θ̂ − θ)/2), from sin and cos of θ̂ − θ.
fn beta_nll_loss(
    out: &Tensor,
    y: &Tensor,
    u: &Uncertainty,
    w: &Tensor,
) -> candle_core::Result<Tensor> {
    let inv_scale = Tensor::from_vec(
        vec![(1.0 / u.scale[0]) as f32, (1.0 / u.scale[1]) as f32],
        (1, 2),
        &Device::Cpu,
    )?;
    let r_t = (out.narrow(1, 0, 2)? - y.narrow(1, 0, 2)?.broadcast_mul(&inv_scale)?)?;
    let (ch, sh) = (out.narrow(1, 2, 1)?, out.narrow(1, 3, 1)?);
    let (c, s) = (y.narrow(1, 2, 1)?, y.narrow(1, 3, 1)?);
    let norm = (ch.sqr()? + sh.sqr()?)?.affine(1.0, 1e-6)?.sqrt()?;
    let sin_d = (((&sh * &c)? - (&ch * &s)?)? / &norm)?;
    let cos_d = (((&ch * &c)? + (&sh * &s)?)? / &norm)?;
    // 2 sin(Δ/2) = sin Δ / cos(Δ/2): signed, with one minimum (sin Δ alone has one at Δ = π too).
    let cos_half = cos_d.affine(0.5, 0.5)?.relu()?.affine(1.0, 1e-6)?.sqrt()?;
    let r_th = (sin_d / cos_half)?.affine(1.0 / u.scale[2], 0.0)?;
    let r = Tensor::cat(&[&r_t, &r_th], 1)?;
    let (lo, hi) = LOG_VARIANCE_RANGE;
    let lv = out.narrow(1, 4, 3)?.clamp(lo, hi)?;
    let nll = ((&lv + (r.sqr()? * lv.neg()?.exp()?)?)? * 0.5)?;
    let weight = (&lv * u.beta)?.exp()?.detach();
    let cs = (out.narrow(1, 2, 2)? - y.narrow(1, 2, 2)?)?
        .sqr()?
        .broadcast_mul(&w.narrow(1, 2, 2)?)?
        .mean_all()?;
    (nll * weight)?.mean_all()? + cs
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    /// Pairs whose tx follows the features exactly while ty is noise the features cannot see
    /// (a sensor sliding along a flat edge), θ a little noisier on one class than another.
    fn pairs(n: usize, seed: u64) -> Vec<PairExample> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|k| {
                let fi = vec![rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
                let fj = vec![rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
                let tx = 1e-3 * (fj[0] - fi[0]);
                let ty = 5e-3 * rng.random_range(-1.0f64..1.0);
                let th = 0.05 * (fj[1] - fi[1]) + 0.002 * rng.random_range(-1.0f64..1.0);
                PairExample {
                    fi,
                    fj,
                    class: ContactClass::RectEdges,
                    target: [tx as f32, ty as f32, th.cos() as f32, th.sin() as f32],
                    shared_image: k,
                    episode: k / 10,
                }
            })
            .collect()
    }

    fn net(class_conditioned: bool) -> TransformNet {
        let mut cfg = TransformConfig::new(
            FeatureType::Ellipse,
            TransformModel::Nonlinear {
                hidden: vec![32, 32],
            },
            vec![0.0; 2],
            vec![0.5; 2],
        );
        cfg.epochs = 30;
        cfg.pairs_per_epoch = 4000;
        cfg.batch = 128;
        cfg.uncertainty = Some(Uncertainty::new());
        cfg.class_conditioned = class_conditioned;
        TransformNet::new(cfg).unwrap()
    }

    #[test]
    fn the_uncertainty_head_reports_what_the_features_cannot_see() {
        let (train, val) = (pairs(4000, 1), pairs(1000, 2));
        let mut net = net(true);
        net.train(&train, |_, _| {}).unwrap();
        net.calibrate(&val).unwrap();
        let c = net.calibration(&pairs(1000, 3)).unwrap().unwrap();
        // Invisible sliding: σ along y ≥ 10× σ along x.
        assert!(
            c.median_sigma[1] > 10.0 * c.median_sigma[0],
            "median σ {:?}",
            c.median_sigma
        );
        // Fresh pairs from the same distribution: coverage near the Gaussian's at 1σ.
        for k in 0..3 {
            assert!(
                (c.within_1sigma[k] - crate::calibration::GAUSSIAN_1SIGMA).abs() < 0.08,
                "{c:?}"
            );
        }
        let u = net.config.uncertainty.as_ref().unwrap();
        assert!(u.temperature.is_some() && u.design_effect.is_some());
        assert!(net.config.validate().is_ok());
    }

    #[test]
    fn bad_uncertainty_settings_are_named() {
        let mut c = net(true).config;
        c.uncertainty.as_mut().unwrap().temperature_by_class = vec![Some([1.0, -1.0, 1.0]); 4];
        assert!(c.validate().unwrap_err().contains("temperature"));
        let mut c = net(true).config;
        c.uncertainty.as_mut().unwrap().design_effect = Some([0.5, 1.0, f64::NAN]);
        assert!(c.validate().unwrap_err().contains("design_effect"));
        let mut c = net(true).config;
        c.uncertainty.as_mut().unwrap().beta = 2.0;
        assert!(c.validate().unwrap_err().contains("beta"));
    }

    #[test]
    fn a_class_free_network_ignores_the_class() {
        let mut net = net(false);
        net.config.epochs = 2;
        let train = pairs(500, 4);
        net.train(&train, |_, _| {}).unwrap();
        let e = &train[0];
        let a = net.predict(&e.fi, &e.fj, ContactClass::Disc).unwrap();
        let b = net
            .predict(&e.fi, &e.fj, ContactClass::RectCorners)
            .unwrap();
        assert_eq!(a, b);
        assert_eq!(net.config.input_dim(), 5);
    }
}
